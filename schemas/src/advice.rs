//! The advice protocol: how an apprentice (a run's engine, or a sweep's workers) asks an
//! external advisor — another program, or a person behind `irlab human-proxy` — which action to
//! take. Language-neutral: fixed-size little-endian `#[repr(C)]` records, no pointers.
//!
//! Service `irlab/advice` (request-response, in the experiment's iceoryx2 domain, see
//! `irlab::ipc`): a request is a slice of `AdviceQuery`, one per environment that asks in a
//! step of the apprentice's batch; the advisor answers with one or more responses, each a slice
//! of `AdviceAnswer`, in any order and in as many parts as it likes (a person answers one query
//! at a time). Every answer names its query by `id`. The apprentice waits for each query until
//! its deadline (`--advice-timeout-ms`), then keeps its own action. The apprentice notifies the
//! event service `irlab/advice-request` after each request; advisors notify `irlab/advice-answer`
//! after each response (both with event id 1), so nobody needs to poll.
//!
//! With several advisors attached every query goes to all of them; **the first valid answer to
//! arrive is used** and later ones are ignored. An answer whose action is not one of the
//! query's afforded actions, or whose id matches no open query, is rejected and counted, never
//! executed.

use iceoryx2::prelude::ZeroCopySend;

/// No advice: the apprentice keeps its own action.
pub const NO_ADVICE: u8 = 255;

/// One environment asking for advice.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("IrlabAdviceQuery")]
#[repr(C)]
pub struct AdviceQuery {
    /// Unique among the apprentice's open queries; answers echo it. (offset 0, u64)
    pub id: u64,
    /// The run the environment is in: its index in the experiment, 0-based. (offset 8, u64)
    pub run: u64,
    /// The sweep point (0 for `irlab run`). (offset 16, u32)
    pub point: u32,
    /// The episode, 0-based. (offset 20, u32)
    pub episode: u32,
    /// Actions taken so far in this episode. (offset 24, u32)
    pub step: u32,
    /// The state the environment is in (Table II number, 0..=44). (offset 28, u8)
    pub state: u8,
    /// The action the apprentice is about to take (Table III code). (offset 29, u8)
    pub proposed: u8,
    /// The afforded actions: bit `a` set iff action `a` may be taken. (offset 30, u8)
    pub afforded: u8,
    /// Zero. (offset 31, u8)
    pub _pad: u8,
}

/// An advisor's answer to one query.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("IrlabAdviceAnswer")]
#[repr(C)]
pub struct AdviceAnswer {
    /// The `id` of the query answered. (offset 0, u64)
    pub id: u64,
    /// The advised action (Table III code, one of the query's afforded actions), or
    /// `NO_ADVICE` (255). (offset 8, u8)
    pub action: u8,
    /// Zero. (offset 9..16)
    pub _pad: [u8; 7],
}

impl AdviceAnswer {
    pub fn new(id: u64, action: u8) -> AdviceAnswer {
        AdviceAnswer {
            id,
            action,
            _pad: [0; 7],
        }
    }
}
