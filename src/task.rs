//! The table-cleaning task of SPEC.md §1: states with Table II numbering, actions with Table III
//! codes, the transition rules with a reason for every failure, and the reward.
//!
//! Everything here is `const`: the transition table is computed at compile time from the rules,
//! so the engines read plain arrays and the tests check the rules, not a hand-typed table.

use std::fmt;

/// Number of regular states (0..=45); 45 is the final state.
pub const REGULAR_STATES: usize = 46;
/// Number of actions (Table III codes 0..=7).
pub const ACTIONS: usize = 8;
/// The initial state of every episode.
pub const INITIAL: u8 = 0;
/// The final (successful, terminal) state.
pub const FINAL: u8 = 45;
/// The failed state (terminal). It has no Table II number; it is stored after the regular ones.
pub const FAILED: u8 = 46;
/// Regular states an agent acts in: every regular state but the final one.
pub const ACTING_STATES: usize = 45;
/// Number of (acting state, action) pairs: 45 × 8.
pub const PAIRS: usize = ACTING_STATES * ACTIONS;

/// Reward on entering the final state (eq. 6).
pub const REWARD_FINAL: f32 = 1.0;
/// Reward on entering the failed state (eq. 6).
pub const REWARD_FAILED: f32 = -1.0;
/// Reward on every other step (eq. 6).
pub const REWARD_STEP: f32 = -0.01;

/// A side of the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    Left,
    Right,
}

/// Where the hand is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Place {
    Home,
    Side(Side),
}

/// What the hand holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Held {
    Free,
    Sponge,
    Cup,
}

/// The state variables of a regular state. `cup` is `None` once both sides are clean (states
/// 42–45), where the cup's position is forgotten.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Situation {
    pub left_clean: bool,
    pub right_clean: bool,
    pub cup: Option<Side>,
    pub hand: Place,
    pub held: Held,
}

/// The eight actions, by their Table III code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Action {
    GetSponge = 0,
    GetCup = 1,
    DropSponge = 2,
    DropCup = 3,
    GoHome = 4,
    GoLeft = 5,
    GoRight = 6,
    Clean = 7,
}

impl Action {
    pub const ALL: [Action; ACTIONS] = [
        Action::GetSponge,
        Action::GetCup,
        Action::DropSponge,
        Action::DropCup,
        Action::GoHome,
        Action::GoLeft,
        Action::GoRight,
        Action::Clean,
    ];

    pub const fn from_code(code: u8) -> Option<Action> {
        if (code as usize) < ACTIONS {
            Some(Action::ALL[code as usize])
        } else {
            None
        }
    }

    pub const fn code(self) -> u8 {
        self as u8
    }

    /// The action's name as the paper writes it ("get sponge").
    pub const fn name(self) -> &'static str {
        match self {
            Action::GetSponge => "get sponge",
            Action::GetCup => "get cup",
            Action::DropSponge => "drop sponge",
            Action::DropCup => "drop cup",
            Action::GoHome => "go home",
            Action::GoLeft => "go left",
            Action::GoRight => "go right",
            Action::Clean => "clean",
        }
    }
}

impl fmt::Display for Action {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Why an action leads to the failed state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Failure {
    /// A get with something already in the hand.
    HandOccupied(Held),
    /// Get sponge away from home, where the sponge is stored.
    SpongeNotHere,
    /// Get cup where the cup is not.
    CupNotHere,
    /// Drop sponge without holding it.
    NotHoldingSponge,
    /// Drop sponge at a side of the table: the sponge is lost.
    SpongeLost,
    /// Drop cup without holding it.
    NotHoldingCup,
    /// Go where the hand already is.
    AlreadyThere,
    /// Go home carrying the cup: the cup is lost.
    CupLost,
    /// Clean with an empty hand.
    NothingToCleanWith,
    /// Clean with the cup in hand: the cup breaks.
    CupInHand,
    /// Clean at home, where there is no table.
    NoTableAtHome,
    /// Clean the side where the cup stands: the cup breaks.
    CupOnSide,
    /// Clean a side that is already clean.
    AlreadyClean,
}

impl fmt::Display for Failure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Failure::HandOccupied(held) => {
                let what = match held {
                    Held::Sponge => "the sponge",
                    Held::Cup => "the cup",
                    Held::Free => "nothing",
                };
                write!(f, "the hand already holds {what}")
            }
            Failure::SpongeNotHere => f.write_str("the sponge is stored at home, not here"),
            Failure::CupNotHere => f.write_str("the cup is not where the hand is"),
            Failure::NotHoldingSponge => f.write_str("the hand does not hold the sponge"),
            Failure::SpongeLost => f.write_str("the sponge dropped away from home is lost"),
            Failure::NotHoldingCup => f.write_str("the hand does not hold the cup"),
            Failure::AlreadyThere => f.write_str("the hand is already there"),
            Failure::CupLost => f.write_str("the cup carried home is lost"),
            Failure::NothingToCleanWith => {
                f.write_str("there is nothing in the hand to clean with")
            }
            Failure::CupInHand => f.write_str("cleaning with the cup in hand breaks the cup"),
            Failure::NoTableAtHome => f.write_str("there is no table to clean at home"),
            Failure::CupOnSide => f.write_str("cleaning where the cup stands breaks the cup"),
            Failure::AlreadyClean => f.write_str("this side is already clean"),
        }
    }
}

/// Table II, offsets 0..=13 within a block: (cup, hand, held).
const BLOCK: [(Side, Place, Held); 14] = [
    (Side::Left, Place::Home, Held::Free),
    (Side::Left, Place::Home, Held::Sponge),
    (Side::Left, Place::Side(Side::Left), Held::Free),
    (Side::Left, Place::Side(Side::Left), Held::Sponge),
    (Side::Left, Place::Side(Side::Left), Held::Cup),
    (Side::Left, Place::Side(Side::Right), Held::Free),
    (Side::Left, Place::Side(Side::Right), Held::Sponge),
    (Side::Right, Place::Home, Held::Free),
    (Side::Right, Place::Home, Held::Sponge),
    (Side::Right, Place::Side(Side::Left), Held::Free),
    (Side::Right, Place::Side(Side::Left), Held::Sponge),
    (Side::Right, Place::Side(Side::Right), Held::Free),
    (Side::Right, Place::Side(Side::Right), Held::Sponge),
    (Side::Right, Place::Side(Side::Right), Held::Cup),
];

/// States 42..=45, both sides clean: (hand, held).
const BOTH_CLEAN: [(Place, Held); 4] = [
    (Place::Side(Side::Left), Held::Sponge),
    (Place::Side(Side::Right), Held::Sponge),
    (Place::Home, Held::Sponge),
    (Place::Home, Held::Free),
];

const fn place_eq(a: Place, b: Place) -> bool {
    matches!(
        (a, b),
        (Place::Home, Place::Home)
            | (Place::Side(Side::Left), Place::Side(Side::Left))
            | (Place::Side(Side::Right), Place::Side(Side::Right))
    )
}

const fn held_eq(a: Held, b: Held) -> bool {
    a as u8 == b as u8
}

const fn side_eq(a: Side, b: Side) -> bool {
    a as u8 == b as u8
}

/// The state variables of regular state `state` (0..=45), or `None` for any other number.
pub const fn situation(state: u8) -> Option<Situation> {
    if state < 42 {
        let block = state / 14;
        let (cup, hand, held) = BLOCK[(state % 14) as usize];
        Some(Situation {
            left_clean: block == 1,
            right_clean: block == 2,
            cup: Some(cup),
            hand,
            held,
        })
    } else if state <= FINAL {
        let (hand, held) = BOTH_CLEAN[(state - 42) as usize];
        Some(Situation {
            left_clean: true,
            right_clean: true,
            cup: None,
            hand,
            held,
        })
    } else {
        None
    }
}

/// The Table II number of a situation, or `None` if the situation is not a regular state (for
/// example the cup held at home).
pub const fn state_number(s: Situation) -> Option<u8> {
    if s.left_clean && s.right_clean {
        let mut i = 0;
        while i < BOTH_CLEAN.len() {
            let (hand, held) = BOTH_CLEAN[i];
            if place_eq(hand, s.hand) && held_eq(held, s.held) {
                return Some(42 + i as u8);
            }
            i += 1;
        }
        return None;
    }
    let block = if s.left_clean {
        1
    } else if s.right_clean {
        2
    } else {
        0
    };
    let Some(cup_side) = s.cup else {
        return None;
    };
    let mut i = 0;
    while i < BLOCK.len() {
        let (cup, hand, held) = BLOCK[i];
        if side_eq(cup, cup_side) && place_eq(hand, s.hand) && held_eq(held, s.held) {
            return Some(14 * block + i as u8);
        }
        i += 1;
    }
    None
}

const fn is_clean(s: &Situation, side: Side) -> bool {
    match side {
        Side::Left => s.left_clean,
        Side::Right => s.right_clean,
    }
}

const fn go(s: Situation, to: Place) -> Result<Situation, Failure> {
    if place_eq(s.hand, to) {
        return Err(Failure::AlreadyThere);
    }
    let mut next = s;
    next.hand = to;
    if held_eq(s.held, Held::Cup) {
        match to {
            Place::Home => return Err(Failure::CupLost),
            Place::Side(side) => next.cup = Some(side),
        }
    }
    Ok(next)
}

/// The rules of SPEC.md §1 on state variables: the effect of `action`, or why it fails.
pub const fn apply(s: Situation, action: Action) -> Result<Situation, Failure> {
    let mut next = s;
    match action {
        Action::GetSponge => {
            if !held_eq(s.held, Held::Free) {
                return Err(Failure::HandOccupied(s.held));
            }
            if !place_eq(s.hand, Place::Home) {
                return Err(Failure::SpongeNotHere);
            }
            next.held = Held::Sponge;
        }
        Action::GetCup => {
            if !held_eq(s.held, Held::Free) {
                return Err(Failure::HandOccupied(s.held));
            }
            match (s.hand, s.cup) {
                (Place::Side(hand), Some(cup)) if side_eq(hand, cup) => next.held = Held::Cup,
                _ => return Err(Failure::CupNotHere),
            }
        }
        Action::DropSponge => {
            if !held_eq(s.held, Held::Sponge) {
                return Err(Failure::NotHoldingSponge);
            }
            if !place_eq(s.hand, Place::Home) {
                return Err(Failure::SpongeLost);
            }
            next.held = Held::Free;
        }
        Action::DropCup => {
            if !held_eq(s.held, Held::Cup) {
                return Err(Failure::NotHoldingCup);
            }
            next.held = Held::Free;
        }
        Action::GoHome => return go(s, Place::Home),
        Action::GoLeft => return go(s, Place::Side(Side::Left)),
        Action::GoRight => return go(s, Place::Side(Side::Right)),
        Action::Clean => {
            match s.held {
                Held::Free => return Err(Failure::NothingToCleanWith),
                Held::Cup => return Err(Failure::CupInHand),
                Held::Sponge => {}
            }
            let Place::Side(side) = s.hand else {
                return Err(Failure::NoTableAtHome);
            };
            if is_clean(&s, side) {
                return Err(Failure::AlreadyClean);
            }
            if let Some(cup) = s.cup
                && side_eq(cup, side)
            {
                return Err(Failure::CupOnSide);
            }
            match side {
                Side::Left => next.left_clean = true,
                Side::Right => next.right_clean = true,
            }
            if next.left_clean && next.right_clean {
                next.cup = None;
            }
        }
    }
    Ok(next)
}

/// The effect of `action` in regular acting state `state` (0..=44): the next regular state, or
/// why the action fails. Panics (at compile time for the table) if the rules leave the state space.
pub const fn transition(state: u8, action: Action) -> Result<u8, Failure> {
    let Some(s) = situation(state) else {
        panic!("transition from a state that is not regular");
    };
    match apply(s, action) {
        Ok(next) => match state_number(next) {
            Some(n) => Ok(n),
            None => panic!("the rules produced a situation outside Table II"),
        },
        Err(f) => Err(f),
    }
}

const fn build_next() -> [[u8; ACTIONS]; ACTING_STATES] {
    let mut table = [[FAILED; ACTIONS]; ACTING_STATES];
    let mut s = 0;
    while s < ACTING_STATES {
        let mut a = 0;
        while a < ACTIONS {
            if let Ok(n) = transition(s as u8, Action::ALL[a]) {
                table[s][a] = n;
            }
            a += 1;
        }
        s += 1;
    }
    table
}

/// `NEXT[s][a]`: the state entered by action `a` in acting state `s`; `FAILED` if it fails.
pub const NEXT: [[u8; ACTIONS]; ACTING_STATES] = build_next();

const fn build_oracle_masks() -> [u8; ACTING_STATES] {
    let mut masks = [0u8; ACTING_STATES];
    let mut s = 0;
    while s < ACTING_STATES {
        let mut a = 0;
        while a < ACTIONS {
            if NEXT[s][a] != FAILED {
                masks[s] |= 1 << a;
            }
            a += 1;
        }
        s += 1;
    }
    masks
}

/// The task's own affordances: bit `a` of `ORACLE_MASKS[s]` is set iff action `a` does not fail
/// in acting state `s`.
pub const ORACLE_MASKS: [u8; ACTING_STATES] = build_oracle_masks();

/// The next state of a pair, total over all 360 acting pairs.
pub const fn next_state(state: u8, action: u8) -> u8 {
    NEXT[state as usize][action as usize]
}

/// Whether `state` ends an episode (final or failed).
pub const fn is_terminal(state: u8) -> bool {
    state == FINAL || state == FAILED
}

/// The reward for entering `state` (eq. 6).
pub const fn reward(state: u8) -> f32 {
    match state {
        FINAL => REWARD_FINAL,
        FAILED => REWARD_FAILED,
        _ => REWARD_STEP,
    }
}

/// The paper's 15-action example episode (§IV), from state 0 to the final state.
pub const PAPER_EPISODE: [Action; 15] = [
    Action::GetSponge,
    Action::GoRight,
    Action::Clean,
    Action::GoHome,
    Action::DropSponge,
    Action::GoLeft,
    Action::GetCup,
    Action::GoRight,
    Action::DropCup,
    Action::GoHome,
    Action::GetSponge,
    Action::GoLeft,
    Action::Clean,
    Action::GoHome,
    Action::DropSponge,
];

fn place_words(p: Place) -> &'static str {
    match p {
        Place::Home => "at home",
        Place::Side(Side::Left) => "at the left side",
        Place::Side(Side::Right) => "at the right side",
    }
}

impl Situation {
    /// The situation in words, for people: sides, cup, hand and what it holds.
    pub fn describe(&self) -> String {
        let sides = match (self.left_clean, self.right_clean) {
            (false, false) => "both sides dirty",
            (true, false) => "left side clean, right side dirty",
            (false, true) => "left side dirty, right side clean",
            (true, true) => "both sides clean",
        };
        let cup = match (self.held, self.cup) {
            (Held::Cup, _) => "cup in the hand",
            (_, Some(Side::Left)) => "cup on the left side",
            (_, Some(Side::Right)) => "cup on the right side",
            (_, None) => "cup put away",
        };
        let held = match self.held {
            Held::Free => "holding nothing",
            Held::Sponge => "holding the sponge",
            Held::Cup => "holding the cup",
        };
        format!("{sides}; {cup}; hand {} {held}", place_words(self.hand))
    }
}

/// A description of any state number, including the failed state.
pub fn describe_state(state: u8) -> String {
    match situation(state) {
        Some(s) if state == FINAL => format!("{} (final: task complete)", s.describe()),
        Some(s) => s.describe(),
        None if state == FAILED => "failed state (the task can no longer be completed)".into(),
        None => format!("no such state {state}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::VecDeque;

    #[test]
    fn every_regular_state_round_trips_through_its_situation() {
        for s in 0..REGULAR_STATES as u8 {
            assert_eq!(state_number(situation(s).unwrap()), Some(s));
        }
        assert!(situation(46).is_none());
    }

    #[test]
    fn table_two_examples() {
        let s0 = situation(0).unwrap();
        assert_eq!(
            (s0.left_clean, s0.right_clean, s0.cup, s0.hand, s0.held),
            (false, false, Some(Side::Left), Place::Home, Held::Free)
        );
        let s18 = situation(18).unwrap(); // block 1 offset 4
        assert!(s18.left_clean && !s18.right_clean);
        assert_eq!(s18.held, Held::Cup);
        assert_eq!(s18.hand, Place::Side(Side::Left));
        let s41 = situation(41).unwrap(); // block 2 offset 13
        assert!(!s41.left_clean && s41.right_clean);
        assert_eq!((s41.cup, s41.held), (Some(Side::Right), Held::Cup));
        assert_eq!(situation(45).unwrap().held, Held::Free);
        assert_eq!(situation(44).unwrap().hand, Place::Home);
    }

    #[test]
    fn afforded_and_failing_pair_counts() {
        let afforded: u32 = ORACLE_MASKS.iter().map(|m| m.count_ones()).sum();
        assert_eq!(afforded, 113);
        assert_eq!(PAIRS as u32 - afforded, 247);
    }

    #[test]
    fn every_failure_has_a_reason_and_every_success_a_state() {
        for s in 0..ACTING_STATES as u8 {
            for a in Action::ALL {
                match transition(s, a) {
                    Ok(n) => assert!((n as usize) < REGULAR_STATES),
                    Err(reason) => assert!(!reason.to_string().is_empty()),
                }
            }
        }
    }

    fn distances_from(start: u8) -> [Option<u32>; REGULAR_STATES] {
        let mut dist = [None; REGULAR_STATES];
        dist[start as usize] = Some(0);
        let mut queue = VecDeque::from([start]);
        while let Some(s) = queue.pop_front() {
            if s == FINAL {
                continue;
            }
            for a in 0..ACTIONS as u8 {
                let n = next_state(s, a);
                if n != FAILED && dist[n as usize].is_none() {
                    dist[n as usize] = Some(dist[s as usize].unwrap() + 1);
                    queue.push_back(n);
                }
            }
        }
        dist
    }

    #[test]
    fn all_states_reachable_and_shortest_path_is_fifteen() {
        let dist = distances_from(INITIAL);
        assert!(dist.iter().all(Option::is_some), "unreachable: {dist:?}");
        assert_eq!(dist[FINAL as usize], Some(15));
    }

    #[test]
    fn final_state_reachable_from_every_regular_state() {
        for s in 0..REGULAR_STATES as u8 {
            assert!(
                distances_from(s)[FINAL as usize].is_some(),
                "final not reachable from {s}"
            );
        }
    }

    #[test]
    fn the_papers_episode_ends_in_the_final_state() {
        let mut s = INITIAL;
        for (i, a) in PAPER_EPISODE.iter().enumerate() {
            s = transition(s, *a).unwrap_or_else(|f| panic!("step {i} ({a}) fails: {f}"));
        }
        assert_eq!(s, FINAL);
    }

    #[test]
    fn rewards_follow_equation_six() {
        assert_eq!(reward(FINAL), 1.0);
        assert_eq!(reward(FAILED), -1.0);
        assert_eq!(reward(17), -0.01);
    }

    #[test]
    fn specific_failures_have_the_specified_reasons() {
        use Action::*;
        assert_eq!(
            transition(1, GetCup),
            Err(Failure::HandOccupied(Held::Sponge))
        );
        assert_eq!(transition(3, DropSponge), Err(Failure::SpongeLost));
        assert_eq!(transition(4, GoHome), Err(Failure::CupLost));
        assert_eq!(transition(4, Clean), Err(Failure::CupInHand));
        assert_eq!(transition(3, Clean), Err(Failure::CupOnSide));
        assert_eq!(transition(0, GoHome), Err(Failure::AlreadyThere));
        assert_eq!(transition(1, Clean), Err(Failure::NoTableAtHome));
        assert_eq!(transition(42, Clean), Err(Failure::AlreadyClean));
        assert_eq!(transition(2, Clean), Err(Failure::NothingToCleanWith));
        assert_eq!(transition(2, GetSponge), Err(Failure::SpongeNotHere));
        assert_eq!(transition(5, GetCup), Err(Failure::CupNotHere));
        assert_eq!(transition(0, DropCup), Err(Failure::NotHoldingCup));
        assert_eq!(transition(0, DropSponge), Err(Failure::NotHoldingSponge));
        // Carrying the cup from one side to the other moves it; cleaning the last side forgets it.
        assert_eq!(transition(4, GoRight), Ok(13));
        assert_eq!(transition(6 + 14, Clean), Ok(43));
    }
}
