//! Who advises, when, and at what cost: the teaching strategies of interactive RL and the
//! teacher's per-state tables they read. The teacher is a frozen Q-table (the trainer); what
//! depends on it alone — its best and worst afforded action, and whether a state is important
//! to it — is computed once per experiment (`AdvicePolicy`), so engines never see the table.
//!
//! Strategies (after Torrey & Taylor 2013, Amir et al. 2016; `random` is the paper's): at every
//! step after the first of an episode, the student chooses its own action, then the strategy
//! decides whether the teacher's advice replaces it. One unit of budget is spent each time
//! advice is given, followed or not; nothing is asked, given or attended to once it is spent.

use crate::affordances::Affordances;
use crate::task::{ACTING_STATES, ACTIONS};

/// When advice is given.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, PartialOrd, Ord)]
pub enum Strategy {
    /// The paper's: the teacher advises with probability L (η decay).
    #[default]
    Random,
    /// The teacher advises at every step.
    Early,
    /// The teacher advises in states important to it: I_T(s) ≥ t.
    Importance,
    /// Mistake correcting: in important states, when the student's action is not the teacher's.
    Mistake,
    /// As `mistake`, but the teacher predicts the student's action from what it last saw it
    /// do in the state.
    Predictive,
    /// The student asks when its own gap Δ_S(s) < t_ask.
    AskUncertain,
    /// The student asks when its own gap Δ_S(s) > t_ask.
    AskImportant,
    /// The student asks when uncertain; the teacher then advises only to correct a mistake in
    /// an important state.
    Joint,
    /// Critique instead of advice: the teacher labels the student's action right or wrong
    /// with probability L, and Advise shapes the student's policy with the labels.
    Advise,
}

impl Strategy {
    pub const ALL: [Strategy; 9] = [
        Strategy::Random,
        Strategy::Early,
        Strategy::Importance,
        Strategy::Mistake,
        Strategy::Predictive,
        Strategy::AskUncertain,
        Strategy::AskImportant,
        Strategy::Joint,
        Strategy::Advise,
    ];

    pub const fn name(self) -> &'static str {
        match self {
            Strategy::Random => "random",
            Strategy::Early => "early",
            Strategy::Importance => "importance",
            Strategy::Mistake => "mistake",
            Strategy::Predictive => "predictive",
            Strategy::AskUncertain => "ask-uncertain",
            Strategy::AskImportant => "ask-important",
            Strategy::Joint => "joint",
            Strategy::Advise => "advise",
        }
    }

    pub fn from_name(name: &str) -> Option<Strategy> {
        Strategy::ALL.into_iter().find(|s| s.name() == name)
    }

    /// Uses the probability of feedback L and its decay η.
    pub const fn uses_feedback(self) -> bool {
        matches!(self, Strategy::Random | Strategy::Advise)
    }

    /// Uses the teacher's importance threshold t.
    pub const fn uses_threshold(self) -> bool {
        matches!(
            self,
            Strategy::Importance | Strategy::Mistake | Strategy::Predictive | Strategy::Joint
        )
    }

    /// Uses the student's threshold t_ask.
    pub const fn uses_ask_threshold(self) -> bool {
        matches!(
            self,
            Strategy::AskUncertain | Strategy::AskImportant | Strategy::Joint
        )
    }

    /// Gives advice (every strategy but `advise`, which labels instead).
    pub const fn advises(self) -> bool {
        !matches!(self, Strategy::Advise)
    }

    /// The student starts the exchange (it asks): `asks` counts its questions.
    pub const fn student_asks(self) -> bool {
        matches!(
            self,
            Strategy::AskUncertain | Strategy::AskImportant | Strategy::Joint
        )
    }

    /// The teacher watches every step while the budget lasts (its attention is counted then).
    pub const fn teacher_watches(self) -> bool {
        matches!(
            self,
            Strategy::Early | Strategy::Importance | Strategy::Mistake | Strategy::Predictive
        )
    }
}

impl std::fmt::Display for Strategy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What the strategy sees at a step where the student has chosen `own` in a state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Situation {
    /// Budget is left (or unlimited).
    pub budget_left: bool,
    /// `random`: the feedback coin came up (probability L).
    pub coin: bool,
    /// I_T(s) ≥ t.
    pub important: bool,
    /// The student's own action, and the teacher's best.
    pub own: u8,
    pub best: u8,
    /// `predictive`: the action the teacher last saw executed in this state.
    pub last_seen: Option<u8>,
    /// The student's gap Δ_S(s) and its threshold t_ask.
    pub gap: f32,
    pub ask_threshold: f32,
}

/// What happens at that step: the teacher attends, the student asks, advice is given.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Decision {
    pub attention: bool,
    pub ask: bool,
    pub give: bool,
}

impl Strategy {
    /// The table of the teaching strategies (nothing once the budget is spent).
    pub fn decide(self, at: Situation) -> Decision {
        if !at.budget_left {
            return Decision::default();
        }
        let mistake = at.important && at.own != at.best;
        let uncertain = at.gap < at.ask_threshold;
        match self {
            Strategy::Random => Decision {
                attention: at.coin,
                ask: false,
                give: at.coin,
            },
            Strategy::Early => Decision {
                attention: true,
                ask: false,
                give: true,
            },
            Strategy::Importance => Decision {
                attention: true,
                ask: false,
                give: at.important,
            },
            Strategy::Mistake => Decision {
                attention: true,
                ask: false,
                give: mistake,
            },
            // The teacher cannot see the student's action: it predicts the one it last saw
            // executed here, and a state never seen is predicted wrong.
            Strategy::Predictive => Decision {
                attention: true,
                ask: false,
                give: at.important && at.last_seen != Some(at.best),
            },
            Strategy::AskUncertain => Decision {
                attention: uncertain,
                ask: uncertain,
                give: uncertain,
            },
            Strategy::AskImportant => {
                let asks = at.gap > at.ask_threshold;
                Decision {
                    attention: asks,
                    ask: asks,
                    give: asks,
                }
            }
            Strategy::Joint => Decision {
                attention: uncertain,
                ask: uncertain,
                give: uncertain && mistake,
            },
            Strategy::Advise => Decision::default(),
        }
    }
}

/// The strategy names, as parameters spell them.
pub const STRATEGIES: &[&str] = &[
    "random",
    "early",
    "importance",
    "mistake",
    "predictive",
    "ask-uncertain",
    "ask-important",
    "joint",
    "advise",
];

/// What the teacher advises when it is not consistent (probability 1 − C).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, PartialOrd, Ord)]
pub enum BadAdvice {
    /// Its worst afforded action (the paper's).
    #[default]
    Worst,
    /// A uniformly random afforded action.
    Random,
}

impl BadAdvice {
    pub const fn name(self) -> &'static str {
        match self {
            BadAdvice::Worst => "worst",
            BadAdvice::Random => "random",
        }
    }

    pub fn from_name(name: &str) -> Option<BadAdvice> {
        [BadAdvice::Worst, BadAdvice::Random]
            .into_iter()
            .find(|b| b.name() == name)
    }
}

/// The best and the worst action of a teacher's row over the actions in `mask`, ties to the
/// lowest code (Algorithm 4); (0, 0) for an empty mask.
pub fn best_and_worst(row: &[f32], mask: u8) -> (u8, u8) {
    let best = super::greedy(row, mask);
    let mut worst = 0;
    let mut lowest = f32::INFINITY;
    for a in (0..ACTIONS).filter(|a| mask >> a & 1 == 1) {
        if row[a] < lowest {
            lowest = row[a];
            worst = a as u8;
        }
    }
    (best, worst)
}

/// A row's spread over the actions in `mask`: max − min in f32 (0 for fewer than two actions).
/// I_T(s) of the teacher's row, Δ_S(s) of the student's.
pub fn gap(row: &[f32], mask: u8) -> f32 {
    let mut hi = f32::NEG_INFINITY;
    let mut lo = f32::INFINITY;
    for a in (0..ACTIONS).filter(|a| mask >> a & 1 == 1) {
        hi = hi.max(row[a]);
        lo = lo.min(row[a]);
    }
    if hi < lo { 0.0 } else { hi - lo }
}

/// What the teacher advises in each acting state, derived once from its table over the
/// apprentice's A_s: the best and worst afforded action (ties to the lowest code) and whether
/// the state is important to it, I_T(s) ≥ t. 135 bytes, not a copy of the table, which stays
/// where it is (a file, or another process's shared memory).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AdvicePolicy {
    best: [u8; ACTING_STATES],
    worst: [u8; ACTING_STATES],
    important: [bool; ACTING_STATES],
}

impl AdvicePolicy {
    /// `q` is a teacher table (46 × 8, row-major), `affordances` the apprentice's A_s, `t` the
    /// importance threshold (`None`: no strategy asks, every state counts as important).
    pub fn new(q: &[f32], affordances: &Affordances, threshold: Option<f64>) -> AdvicePolicy {
        assert!(
            q.len() >= ACTING_STATES * ACTIONS,
            "trainer table too short"
        );
        let mut best = [0u8; ACTING_STATES];
        let mut worst = [0u8; ACTING_STATES];
        let mut important = [true; ACTING_STATES];
        for s in 0..ACTING_STATES {
            let row = &q[s * ACTIONS..(s + 1) * ACTIONS];
            let mask = affordances.mask(s as u8);
            (best[s], worst[s]) = best_and_worst(row, mask);
            if let Some(t) = threshold {
                important[s] = gap(row, mask) as f64 >= t;
            }
        }
        AdvicePolicy {
            best,
            worst,
            important,
        }
    }

    pub fn best(&self) -> &[u8; ACTING_STATES] {
        &self.best
    }

    pub fn worst(&self) -> &[u8; ACTING_STATES] {
        &self.worst
    }

    pub fn important(&self) -> &[bool; ACTING_STATES] {
        &self.important
    }

    /// Algorithm 4 for one state given the consistency coin.
    pub fn advise(&self, state: u8, consistent: bool) -> u8 {
        if consistent {
            self.best[state as usize]
        } else {
            self.worst[state as usize]
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn advice_policy_best_and_worst_ties_to_lowest() {
        let mut q = vec![0f32; crate::task::REGULAR_STATES * ACTIONS];
        // State 0 affords 0, 5, 6.
        q[0] = 0.5;
        q[5] = 0.5;
        q[6] = 0.2;
        q[1] = 9.0; // not afforded: never advised
        let p = AdvicePolicy::new(&q, &Affordances::oracle(), Some(0.3));
        assert_eq!(p.advise(0, true), 0);
        assert_eq!(p.advise(0, false), 6);
        assert!(p.important()[0]);
        let p = AdvicePolicy::new(&q, &Affordances::oracle(), Some(0.31));
        assert!(!p.important()[0]);
        q[6] = 0.5;
        let p = AdvicePolicy::new(&q, &Affordances::oracle(), None);
        assert_eq!((p.advise(0, true), p.advise(0, false)), (0, 0));
        assert!(p.important().iter().all(|&i| i));
    }

    #[test]
    fn gaps_over_the_afforded_actions() {
        let row = [1.0, 5.0, 3.0, -2.0, 0.0, 0.0, 0.0, 0.0];
        assert_eq!(gap(&row, 0b0000_0111), 4.0);
        assert_eq!(gap(&row, 0b0000_1001), 3.0);
        assert_eq!(gap(&row, 0b0000_0010), 0.0);
        assert_eq!(gap(&row, 0), 0.0);
    }

    /// Every situation a strategy can meet, small values enough to cover each branch.
    fn situations() -> Vec<Situation> {
        let mut all = Vec::new();
        for budget_left in [false, true] {
            for coin in [false, true] {
                for important in [false, true] {
                    for own in 0..3u8 {
                        for last_seen in [None, Some(0), Some(1)] {
                            for gap in [0.0f32, 0.05, 0.5] {
                                all.push(Situation {
                                    budget_left,
                                    coin,
                                    important,
                                    own,
                                    best: 1,
                                    last_seen,
                                    gap,
                                    ask_threshold: 0.05,
                                });
                            }
                        }
                    }
                }
            }
        }
        all
    }

    #[test]
    fn the_strategies_follow_their_table() {
        for at in situations() {
            for s in Strategy::ALL {
                let d = s.decide(at);
                // Nothing at all once the budget is spent.
                if !at.budget_left {
                    assert_eq!(d, Decision::default(), "{s} {at:?}");
                    continue;
                }
                // Advice is only given where attention is paid; only asking strategies ask.
                assert!(!d.give || d.attention, "{s} {at:?}");
                assert_eq!(d.ask, s.student_asks() && d.attention, "{s} {at:?}");
                // Teacher-initiated strategies watch every step while budget remains.
                if s.teacher_watches() {
                    assert!(d.attention, "{s} {at:?}");
                }
                match s {
                    Strategy::Random => assert_eq!(d.give, at.coin),
                    Strategy::Early => assert!(d.give),
                    Strategy::Importance => assert_eq!(d.give, at.important),
                    // Mistake correcting never advises the teacher's own action.
                    Strategy::Mistake => {
                        assert_eq!(d.give, at.important && at.own != at.best);
                        if at.own == at.best {
                            assert!(!d.give);
                        }
                    }
                    // Predictive does not look at the student's action, only at what it saw.
                    Strategy::Predictive => {
                        assert_eq!(d.give, at.important && at.last_seen != Some(at.best));
                        let other = Situation { own: 2, ..at };
                        assert_eq!(Strategy::Predictive.decide(other), d);
                    }
                    // The student-initiated ones never advise without a question.
                    Strategy::AskUncertain => {
                        assert_eq!((d.ask, d.give), (at.gap < 0.05, at.gap < 0.05))
                    }
                    Strategy::AskImportant => {
                        assert_eq!((d.ask, d.give), (at.gap > 0.05, at.gap > 0.05))
                    }
                    Strategy::Joint => {
                        assert_eq!(d.ask, at.gap < 0.05);
                        assert_eq!(d.give, d.ask && at.important && at.own != at.best);
                    }
                    Strategy::Advise => assert_eq!(d, Decision::default()),
                }
            }
        }
    }

    #[test]
    fn strategy_names_round_trip() {
        for s in Strategy::ALL {
            assert_eq!(Strategy::from_name(s.name()), Some(s));
            assert!(STRATEGIES.contains(&s.name()));
        }
        assert_eq!(STRATEGIES.len(), Strategy::ALL.len());
    }
}
