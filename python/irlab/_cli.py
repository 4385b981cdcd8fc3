"""``python -m irlab._cli sweep|worker ...``: the sweep server's processes, started by
``irlab.sweep`` (the coordinator) and by the coordinator (its workers). The same library code
as ``irlab sweep`` and ``irlab worker``, in processes of their own."""

import signal
import sys

from irlab import _native


def main():
    # As in the irlab executable: Ctrl-C and SIGTERM are the library's to handle (it stops the
    # sweep cleanly), not the interpreter's.
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    sys.exit(_native.cli_main(sys.argv[1:], sys.executable))


if __name__ == "__main__":
    main()
