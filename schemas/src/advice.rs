//! The advice protocol: how an apprentice (a run's engine, or a sweep's workers) asks an
//! external advisor — another program, or a person behind `irlab human-proxy` — which action to
//! take, or whether the action it took was right. Language-neutral: fixed-size little-endian
//! `#[repr(C)]` records, no pointers.
//!
//! Service `irlab/advice` (request-response, in the experiment's iceoryx2 domain, see
//! `irlab::ipc`): a request is a slice of `AdviceQuery`, every question of one apprentice that
//! was open when it was sent (at most one per environment); the advisor answers with one or more
//! responses, each a slice of `AdviceAnswer`, in any order and in as many parts as it likes (a
//! program answers a whole request with one response; a person one question at a time). Every
//! answer names its query by `id`. An apprentice may keep several requests out at once. It
//! waits for each query until its deadline (`--advice-timeout-ms`), then keeps its own action.
//! The apprentice notifies the event service `irlab/advice-request` after each request;
//! advisors notify `irlab/advice-answer` after each response (both with event id 1), so nobody
//! needs to poll.
//!
//! A query's `kind` says what is asked:
//! - `ADVISE_ME` (0): the student asks for advice (strategies `random`, `ask-uncertain`,
//!   `ask-important`, `joint`); the advisor answers an afforded action, or `NO_ADVICE`.
//! - `MAY_DECLINE` (1): the teacher is offered the step (strategies `early`, `importance`,
//!   `mistake`, `predictive`): it advises an afforded action, or declines with `NO_ADVICE`.
//! - `CRITIQUE` (2): `proposed` is the action the student took; the advisor labels it `RIGHT`,
//!   `WRONG`, or answers `NO_ADVICE` (no label) (strategy `advise`).
//!
//! With several advisors attached every query goes to all of them; **the first valid answer to
//! arrive is used** and later ones are ignored. An answer that does not fit its query (an
//! action that is not afforded, a label to a request for advice, an action to a critique), or
//! whose id matches no open query, is rejected and counted, never executed.

use iceoryx2::prelude::ZeroCopySend;

/// No advice (or no label): the apprentice keeps its own action.
pub const NO_ADVICE: u8 = 255;
/// Critique: the action taken was right.
pub const RIGHT: u8 = 254;
/// Critique: the action taken was wrong.
pub const WRONG: u8 = 253;

/// `AdviceQuery::kind`: the student asks for advice.
pub const ADVISE_ME: u8 = 0;
/// `AdviceQuery::kind`: the teacher is offered the step and may decline.
pub const MAY_DECLINE: u8 = 1;
/// `AdviceQuery::kind`: label the action taken right or wrong.
pub const CRITIQUE: u8 = 2;

/// One environment's question.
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
    /// The action the apprentice is about to take (Table III code); with `CRITIQUE`, the
    /// action it took. (offset 29, u8)
    pub proposed: u8,
    /// The afforded actions: bit `a` set iff action `a` may be taken. (offset 30, u8)
    pub afforded: u8,
    /// What is asked: `ADVISE_ME` (0), `MAY_DECLINE` (1) or `CRITIQUE` (2). Older apprentices
    /// sent 0 here. (offset 31, u8)
    pub kind: u8,
}

/// An advisor's answer to one query.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("IrlabAdviceAnswer")]
#[repr(C)]
pub struct AdviceAnswer {
    /// The `id` of the query answered. (offset 0, u64)
    pub id: u64,
    /// To `ADVISE_ME` and `MAY_DECLINE`: the advised action (Table III code, one of the
    /// query's afforded actions) or `NO_ADVICE` (255). To `CRITIQUE`: `RIGHT` (254), `WRONG`
    /// (253) or `NO_ADVICE`. (offset 8, u8)
    pub action: u8,
    /// Zero. (offset 9..16)
    pub _pad: [u8; 7],
}

impl AdviceAnswer {
    pub const fn new(id: u64, action: u8) -> AdviceAnswer {
        AdviceAnswer {
            id,
            action,
            _pad: [0; 7],
        }
    }
}

/// Whether `action` is a valid answer to a query of `kind` in a state affording `afforded`.
pub const fn fits(kind: u8, afforded: u8, action: u8) -> bool {
    match (kind, action) {
        (_, NO_ADVICE) => true,
        (CRITIQUE, a) => a == RIGHT || a == WRONG,
        (_, a) => a < 8 && afforded >> a & 1 == 1,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{offset_of, size_of};

    #[test]
    fn the_records_have_the_documented_layout() {
        assert_eq!(size_of::<AdviceQuery>(), 32);
        assert_eq!(
            [
                offset_of!(AdviceQuery, id),
                offset_of!(AdviceQuery, run),
                offset_of!(AdviceQuery, point),
                offset_of!(AdviceQuery, episode),
                offset_of!(AdviceQuery, step),
                offset_of!(AdviceQuery, state),
                offset_of!(AdviceQuery, proposed),
                offset_of!(AdviceQuery, afforded),
                offset_of!(AdviceQuery, kind),
            ],
            [0, 8, 16, 20, 24, 28, 29, 30, 31]
        );
        assert_eq!(size_of::<AdviceAnswer>(), 16);
        assert_eq!(
            [
                offset_of!(AdviceAnswer, id),
                offset_of!(AdviceAnswer, action)
            ],
            [0, 8]
        );
    }

    #[test]
    fn answers_fit_their_kind() {
        let afforded = 0b0110_0001;
        for kind in [ADVISE_ME, MAY_DECLINE] {
            assert!(fits(kind, afforded, 0) && fits(kind, afforded, 6));
            assert!(!fits(kind, afforded, 1) && !fits(kind, afforded, 8));
            assert!(!fits(kind, afforded, RIGHT) && !fits(kind, afforded, WRONG));
            assert!(fits(kind, afforded, NO_ADVICE));
        }
        assert!(fits(CRITIQUE, afforded, RIGHT) && fits(CRITIQUE, afforded, WRONG));
        assert!(fits(CRITIQUE, afforded, NO_ADVICE) && !fits(CRITIQUE, afforded, 0));
    }
}
