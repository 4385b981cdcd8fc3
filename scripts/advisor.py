#!/usr/bin/env python3
"""An external advisor for `irlab run --method irl --advisor external`, written in Python.

It advises like irlab's frozen trainer with consistency C = 1 (the afforded action with the
highest Q-value, ties to the lowest code) whenever asked or offered a step (it is the teacher of
`early` for the strategies that let it decline), and labels a critique (`--advice advise`) right
iff the action taken is that action. It shares only the advice protocol with irlab
(`schemas/src/advice.rs`): in the experiment's iceoryx2 domain (see `scope_config`), the
apprentice sends requests on the request-response service `irlab/advice`, each a slice of
32-byte queries (every question it has open), and notifies `irlab/advice-request`; advisors
answer with responses, slices of 16-byte answers naming their query by id (here one response
per request), and notify `irlab/advice-answer`. Both events use event id 1.

A request is answered without a Python loop over its questions: the queries are read in place
as 32-bit words, each question's (state, proposed, afforded, kind) word is looked up in a table
of answers filled as new words appear, and the answers are written in place with strided
copies. So the cost per request is a few microseconds plus a few tens of nanoseconds per
question.

Usage: irlab trainer-table --trainer T > T.csv
       python3 scripts/advisor.py --attach DIR --q-csv T.csv     (stop: Ctrl-C or SIGTERM)
"""

import argparse
import contextlib
import ctypes
import glob
import os
import signal
import sys
import time
from typing import Optional

import iceoryx2 as iox2

NO_ADVICE = 255  # the apprentice keeps its own action (or: no label)
RIGHT, WRONG = 254, 253  # labels of a critique
ADVISE_ME, MAY_DECLINE, CRITIQUE = 0, 1, 2  # what a query asks (its `kind`)
# Service limits exactly as irlab creates them (src/advice.rs): an opener may ask for no more
# than the creator, and this advisor may be the creator.
APPRENTICES, ADVISORS = 64 + 16, 8
REQUESTS_IN_FLIGHT = 2  # per apprentice (src/advice.rs); the service allows one more
SPIN_S = 50e-6  # how long to look for the next request before sleeping
NODES = APPRENTICES + ADVISORS + 8
IPC = iox2.ServiceType.Ipc


class AdviceQuery(ctypes.Structure):
    """One environment asking for advice (`#[repr(C)]`, little-endian, 32 bytes)."""
    _fields_ = [
        ("id", ctypes.c_uint64),  # offset 0: unique among open queries; answers echo it
        ("run", ctypes.c_uint64),  # offset 8: the run's index in the experiment
        ("point", ctypes.c_uint32),  # offset 16: the sweep point (0 for `irlab run`)
        ("episode", ctypes.c_uint32),  # offset 20: 0-based
        ("step", ctypes.c_uint32),  # offset 24: actions taken so far in this episode
        ("state", ctypes.c_uint8),  # offset 28: Table II state number, 0..=44
        ("proposed", ctypes.c_uint8),  # offset 29: the action the apprentice would take
        ("afforded", ctypes.c_uint8),  # offset 30: bit a set iff action a may be taken
        ("kind", ctypes.c_uint8),  # offset 31: ADVISE_ME, MAY_DECLINE or CRITIQUE
    ]
    # The name irlab registers the type under; iceoryx2 refuses to connect under any other.
    type_name = staticmethod(lambda: "IrlabAdviceQuery")


class AdviceAnswer(ctypes.Structure):
    """An advisor's answer to one query (16 bytes)."""
    _fields_ = [
        ("id", ctypes.c_uint64),  # offset 0: the id of the query answered
        # offset 8: an afforded action (Table III) or NO_ADVICE; to a critique RIGHT, WRONG or
        # NO_ADVICE
        ("action", ctypes.c_uint8),
        ("_pad", ctypes.c_uint8 * 7),  # offsets 9..16: zero
    ]
    type_name = staticmethod(lambda: "IrlabAdviceAnswer")


def fnv1a_64(data: bytes) -> int:
    """FNV-1a, 64-bit."""
    h = 0xCBF29CE484222325
    for b in data:
        h = ((h ^ b) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def scope_config(directory: str):
    """The iceoryx2 domain of the experiment writing to `directory`, as irlab's `Scope::for_dir`:
    id = FNV-1a (64-bit) of the canonical path in 16 hex digits, prefix `irlab_<id>_`, root
    `<temp dir>/irlab-<id>/`."""
    scope = f"{fnv1a_64(os.fsencode(os.path.realpath(directory))):016x}"
    temp = os.environ.get("TMPDIR", "/tmp")  # as Rust's std::env::temp_dir()
    config = iox2.config.default()
    config.global_cfg.prefix = iox2.FileName.new(f"irlab_{scope}_")
    config.global_cfg.root_path = iox2.Path.new(os.path.join(temp, f"irlab-{scope}") + "/")
    return config


def best(q: dict, state: int, afforded: int) -> Optional[int]:
    """The afforded action with the highest Q-value, ties to the lowest code."""
    allowed = [a for a in range(8) if afforded >> a & 1]
    if not allowed or state >= 45:  # nothing to choose from, or the final state
        return None
    return max(allowed, key=lambda a: (q[state][a], -a))


def decide(q: dict, query: AdviceQuery) -> int:
    """The answer to one query (the reference for `Answers`, which answers many at once)."""
    action = best(q, query.state, query.afforded)
    if action is None:
        return NO_ADVICE
    if query.kind == CRITIQUE:
        return RIGHT if query.proposed == action else WRONG
    return action


class Answers(dict):
    """Answers by a query's last 32-bit word (state | proposed << 8 | afforded << 16 |
    kind << 24, little-endian), computed the first time a word is seen."""

    def __init__(self, q: dict):
        super().__init__()
        self.q = q

    def __missing__(self, word: int) -> int:
        query = AdviceQuery(state=word & 0xFF, proposed=word >> 8 & 0xFF,
                            afforded=word >> 16 & 0xFF, kind=word >> 24)
        self[word] = answer = decide(self.q, query)
        return answer


def answer(request, answers: Answers) -> int:
    """Answers every query of `request` in one response; returns how many were sent."""
    # The element count is in the header: iceoryx2 0.10.0's `payload().len()` counts bytes, not
    # elements (eclipse-iceoryx/iceoryx2#1533).
    n = request.header.number_of_elements
    queries = memoryview((ctypes.c_char * (32 * n)).from_address(request.payload_ptr)).cast("B")
    try:
        codes = bytes(map(answers.__getitem__, queries.cast("I")[7::8].tolist()))
        response = request.loan_slice_uninit(n)
        out = memoryview((ctypes.c_char * (16 * n)).from_address(response.payload_ptr)).cast("B")
        for k in range(8):  # the id, byte by byte (offsets 0..8 of both records)
            out[k::16] = queries[k::32]
        out[8::16] = codes
        zeros = bytes(n)
        for k in range(9, 16):  # the padding
            out[k::16] = zeros
        response.assume_init().send()
        return n
    except (iox2.LoanError, iox2.SendError):
        return 0  # the apprentice stopped waiting for these (timed out, or gone)
    finally:
        request.delete()


def tidy(config) -> None:
    """If we leave last, removes what irlab's `Scope::tidy` would (node counter, empty folders)."""
    if any(isinstance(n, iox2.NodeState.Alive) for n in iox2.Node.list(IPC, config)):
        return
    prefix = glob.escape(config.global_cfg.prefix.to_string())
    for path in glob.glob(f"/dev/shm/{prefix}*.global_mgmt"):
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)
    for folder, _, _ in os.walk(config.global_cfg.root_path.to_string(), topdown=False):
        with contextlib.suppress(OSError):  # not empty
            os.rmdir(folder)


def main() -> int:
    assert sys.byteorder == "little", "the advice protocol is little-endian, read in place"
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--attach", required=True, help="the experiment's output directory")
    parser.add_argument("--q-csv", required=True, help="from `irlab trainer-table`")
    args = parser.parse_args()
    with open(args.q_csv) as f:  # a header, then rows `state,a0..a7`
        rows = [line.split(",") for line in f][1:]
    q = {int(row[0]): [float(v) for v in row[1:]] for row in rows}
    answers = Answers(q)
    os.makedirs(args.attach, exist_ok=True)  # as `irlab advisor`: attach before the run starts
    config = scope_config(args.attach)

    # Hold SIGINT and SIGTERM back until iceoryx2's handlers, installed by the first `node.wait`.
    held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    name = iox2.NodeName.new(f"irlab-advisor-py-{os.getpid()}")
    node = iox2.NodeBuilder.new().name(name).config(config).create(IPC)
    node.wait(iox2.Duration.from_secs(0))
    signal.pthread_sigmask(signal.SIG_SETMASK, held)

    service = (
        node.service_builder(iox2.ServiceName.new("irlab/advice"))
        .request_response(iox2.Slice[AdviceQuery], iox2.Slice[AdviceAnswer])
        .max_clients(APPRENTICES).max_servers(ADVISORS).max_nodes(NODES)
        .max_active_requests_per_client(REQUESTS_IN_FLIGHT + 1).max_response_buffer_size(4)
        .enable_safe_overflow_for_requests(False).enable_safe_overflow_for_responses(False)
        .open_or_create()
    )
    server = service.server_builder().initial_max_slice_len(1024)
    server = server.allocation_strategy(iox2.AllocationStrategy.PowerOfTwo).create()
    requests, answered = (
        node.service_builder(iox2.ServiceName.new(f"irlab/advice-{which}")).event()
        .max_listeners(APPRENTICES + ADVISORS).max_notifiers(APPRENTICES + ADVISORS)
        .max_nodes(NODES).open_or_create() for which in ("request", "answer")
    )
    requests = requests.listener_builder().create()
    answered = answered.notifier_builder().default_event_id(iox2.EventId.new(1)).create()
    print(f"advisor.py: advising {args.attach} (Ctrl-C to stop)", file=sys.stderr, flush=True)

    count = 0
    try:
        while True:
            # An apprentice that just got answers asks again within microseconds: look for a
            # moment before sleeping on the request event (which wakes us now and then anyway).
            spin_until = time.perf_counter() + SPIN_S
            while not server.has_requests and time.perf_counter() < spin_until:
                pass
            if not server.has_requests:
                requests.timed_wait(iox2.Duration.from_millis(100))
            node.wait(iox2.Duration.from_secs(0))  # raises once SIGINT or SIGTERM arrived
            while (request := server.receive()) is not None:
                if sent := answer(request, answers):
                    answered.notify()
                    count += sent
    except (iox2.NodeWaitFailure, iox2.ListenerWaitError) as stop:  # SIGINT or SIGTERM
        if isinstance(stop, iox2.ListenerWaitError) and str(stop) != "InterruptSignal":
            raise
    print(f"advisor.py: answered {count} questions", file=sys.stderr)
    del answered, requests, server, service, node  # our ports, then our node, are gone
    tidy(config)
    return 0


if __name__ == "__main__":
    sys.exit(main())
