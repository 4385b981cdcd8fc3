//! The experiment compiled for the kernels (from `Tables`): compact rows of the allowed actions,
//! and 48-entry per-state tables that say everything a step needs about the state it enters.
//!
//! A state's allowed actions A(s) (all 8 for `rl`, A_s otherwise) occupy *slots* 0..n(s) of its
//! row, in code order; the kernels work in slots only and never see action codes. A lane's
//! table is `ROWS` rows of `stride` floats; slots from n(s) to the stride hold −∞, so a greedy
//! choice compares values only, and ties go to the lowest slot = the lowest code. A dead end
//! has one slot (action 0, value 0: the reference zeroes its row and can only ever choose from
//! it in the initial state, where `ExperimentSpec::build` refuses a dead end anyway).

use crate::engine::explore::{self, Exploration, Rule};
use crate::engine::{Q_ROWS, Strategy, TABLE_STATES, Tables, Update};
use crate::rng::{Chance, high, low, pick_index};
use crate::task::{self, ACTING_STATES, ACTIONS, FAILED, FINAL, INITIAL, PAIRS, REGULAR_STATES};

/// Rows of a lane's table: every state with a Q row.
pub const ROWS: usize = Q_ROWS;

/// Values of a table as the reference keeps it: the regular states' rows of 8.
pub const FULL: usize = REGULAR_STATES * ACTIONS;

/// Steps of a block: draws are generated this many steps ahead.
pub const BLOCK: usize = 32;

/// Entries of a per-state table: the states with a Q row, padded to a power of two.
pub const TABLE: usize = 64;

/// A per-state table of 32-bit entries, aligned for vector loads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(C, align(64))]
pub struct StateTable(pub [u32; TABLE]);

/// Per state, its words of `Layout::props`, `next[0]` and `next[1]` side by side (and a 0): the
/// three read at once, where loads per lane are cheaper than gathers (`Simd::state_facts`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(C, align(64))]
pub struct StateFacts(pub [[u32; 4]; TABLE]);

/// Fields of `Layout::props`: what entering a state s' means, and the facts of the state where
/// the next action is then chosen (s', or the initial state when s' stops).
pub mod prop {
    /// How entering s' ends the episode: 0 it does not, 1 success, 2 failure, 3 dead end.
    pub const KIND: u32 = 0b11;
    /// Entering s' sets Q(s, a) to `failure_q` instead of the update.
    pub const FAILURE_Q: u32 = 0b100;
    /// Bits 0–3 index the reward table (bit 3 is always 0).
    pub const REWARD_INDEX: u32 = 0b1111;
    /// The trainer's best and worst slot in the chosen-in state (irl).
    pub const BEST_SHIFT: u32 = 4;
    pub const WORST_SHIFT: u32 = 8;
    pub const SLOT_BITS: u32 = 0b111;
    /// The chosen-in state is important to the trainer: I_T(s) ≥ t.
    pub const IMPORTANT: u32 = 1 << 12;
    /// Where the chosen-in state's row starts in a lane's table (floats).
    pub const ROW_SHIFT: u32 = 16;
    pub const ROW_BITS: u32 = 0xfff;
    /// n of the chosen-in state, up to bit 31 (one shift takes it out, as the random slot's
    /// multiply needs it).
    pub const COUNT_SHIFT: u32 = 28;
}

/// Bytes of `Layout::next`: the state a slot leads to, and whether it stops, so that a step
/// knows where the next choice's row starts without reading the entered state's facts (the
/// initial state's row, row 0, after a stop).
pub mod next {
    /// The state entered (`table_u` and `state_facts` read only these bits of an index).
    pub const STATE: u32 = 0x3f;
    /// Set where the state entered stops the episode.
    pub const STOPS: u32 = 0x40;

    const _: () = assert!(
        super::INITIAL == 0 && super::ROWS <= STATE as usize + 1,
        "a stop's row is row 0, the initial state's, and every state fits in STATE"
    );
}

/// Episode records as the kernels store them: one 32-bit value per ended episode, the steps in
/// bits 0–25 and `meta` (the lane, and the kind of stop from bit 4) from bit 26; blocks where
/// a count may not fit keep the two apart (`Records::packed`).
pub mod record {
    pub const META_SHIFT: u32 = 26;
    /// Step counts below this fit beside the meta bits.
    pub const PACKED_STEPS: u32 = 1 << META_SHIFT;
    pub const LANE_BITS: u32 = 0b1111;
    pub const KIND_SHIFT: u32 = 4;

    /// The steps and the meta bits of a packed record.
    #[inline(always)]
    pub fn unpack(word: u32) -> (u32, u32) {
        (word & (PACKED_STEPS - 1), word >> META_SHIFT)
    }
}

/// A probability as the kernels compare it: hits ⇔ `on && bits <= last` (32-bit unsigned), the
/// same decisions as `Chance::hits` (`bits < threshold`, threshold in [0, 2³²]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Coin {
    pub on: bool,
    pub last: u32,
}

impl Coin {
    pub fn new(chance: Chance) -> Coin {
        let threshold = chance.threshold();
        Coin {
            on: threshold > 0,
            last: threshold.saturating_sub(1) as u32,
        }
    }

    #[inline(always)]
    pub fn hits(self, bits: u32) -> bool {
        self.on && bits <= self.last
    }
}

/// The experiment as the kernels read it.
#[derive(Debug, Clone)]
pub struct Layout {
    /// Slots a step reads per row (3, 4 or 8): at least the largest n(s).
    pub slots: usize,
    /// Floats per row (4 or 8).
    pub stride: usize,
    /// Per state s' (a step enters it): the fields of `prop`.
    pub props: StateTable,
    /// Per state s': the states the slots of the chosen-in state lead to, 8 bits each (the
    /// fields of `next`): slots 0–3 in `next[0][s']`, 4–7 in `next[1][s']`.
    pub next: [StateTable; 2],
    /// `props` and `next` by state.
    pub facts: StateFacts,
    /// n(s), 0 for a dead end and the stop states.
    pub count: [u8; ROWS],
    /// The action code of each slot of each state (slot 0 of a dead end: action 0).
    pub actions: [[u8; ACTIONS]; ROWS],
    /// The slot of each allowed action, `NO_SLOT` for the others.
    pub slot_of: [[u8; ACTIONS]; ROWS],
    /// Where each slot of an acting state's compact row starts from (`set_tables`): its action,
    /// or `ACTIONS` (−∞) for the slots after n(s).
    pub start_from: [[u8; ACTIONS]; ACTING_STATES],
    pub dead_end: [bool; ROWS],
    /// The reward of entering s' by `props[s'] & REWARD_INDEX`.
    pub reward: [f32; 8],
    pub explore: Coin,
    /// The exploration rule and its f32 constants (ε-greedy's coin is `explore`).
    pub rule: Rule,
    /// VDBE's weights d = 1/n(s) and 1 − d of each state s, as f32 bits (`explore::vdbe_weights`).
    pub vdbe_d: StateTable,
    pub vdbe_omd: StateTable,
    /// Advise with ε-greedy: πQ of each state's non-greedy and greedy slots, (ε / n, ε / n +
    /// 1 − ε) as f32 bits (`explore::egreedy_base_top`).
    pub advise_base: StateTable,
    pub advise_top: StateTable,
    pub alpha: f32,
    pub gamma: f32,
    /// The value entering the failed state sets (0 when `failure_q` is unset: then no cell has
    /// the `FAILURE_Q` bit).
    pub failure_q: f32,
    pub q_learning: bool,
    pub q_init_max: f32,
    pub max_steps: u32,
    pub episodes: u32,
    /// At most this many episodes of one lane end within a block of `BLOCK` steps: one, then
    /// one per `shortest_episode` steps.
    pub block_episodes: u32,
    pub seed: u64,
    pub advice: Option<AdviceLayout>,
}

/// The built-in trainer's part (irl).
#[derive(Debug, Clone)]
pub struct AdviceLayout {
    /// Per episode (and one more, for a lane whose run is over): the feedback coin's `last`.
    pub feedback: Vec<u32>,
    /// Episodes from this one on never get feedback (L has decayed to 0; L_e never grows).
    pub feedback_until: u32,
    /// The feedback coin when it is the same in every episode (η = 1).
    pub feedback_constant: Option<Coin>,
    pub consistency: Coin,
    /// The strategy, with what it needs beyond the paper's teacher; `None` for the paper's
    /// (`random`, unlimited, always followed, the worst when inconsistent), whose records
    /// need only the advice followed.
    pub teaching: Option<TeachingLayout>,
    /// A third draw z per choice (the follow coin, a random bad advice).
    pub draws_z: bool,
    /// Advise's ln((1 − Ĉ) / Ĉ): πF of a slot is 1 / (1 + exp_f32(Δ · ln_ratio)).
    pub ln_ratio: f32,
}

/// A teaching strategy as the kernels step it (`engine-v2`, "Teaching strategies").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TeachingLayout {
    pub strategy: Strategy,
    /// Advice per run; `None` is unlimited.
    pub budget: Option<u32>,
    /// t_ask, compared in f32 with the student's gap.
    pub ask_threshold: f32,
    /// The follow coin F, from high(z).
    pub follow: Coin,
    /// Inconsistent advice is `pick_index(low(z), n)`, not the worst slot.
    pub bad_random: bool,
}

impl TeachingLayout {
    /// The counts a step's records keep: the others follow from them (`Recorded`).
    pub fn recorded(&self) -> Recorded {
        Recorded {
            given: self.follow != Coin::new(crate::rng::Chance::new(1.0)),
            asks: self.strategy.student_asks(),
            attention: self.strategy.teacher_watches(),
            budget: self.budget.is_some(),
            feedback: self.strategy == Strategy::Advise,
        }
    }
}

/// Which teaching counts the kernels record per episode. Not recorded: `given` equals the
/// advice followed (F = 1), `asks` is 0 (the teacher starts every exchange), `attention`
/// equals `asks` (the student starts it) or `given` (`random`: attention where advice is
/// given), the budget is unlimited, no labels are given (only Advise's teacher labels: then
/// the labels and those that said right are recorded, and the wrong ones follow).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Recorded {
    pub given: bool,
    pub asks: bool,
    pub attention: bool,
    pub budget: bool,
    pub feedback: bool,
}

/// The exploration rules the kernels step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Explore {
    EGreedy,
    Softmax,
    Vdbe,
    VdbeSoftmax,
}

impl Explore {
    /// Whether the rule keeps a per-state ε(s).
    pub const fn is_vdbe(self) -> bool {
        matches!(self, Explore::Vdbe | Explore::VdbeSoftmax)
    }
}

/// Marks an action that has no slot in a state.
pub const NO_SLOT: u8 = u8::MAX;

impl Layout {
    pub fn new(t: &Tables) -> Layout {
        let widest = (0..ACTING_STATES).map(|s| t.count[s]).max().unwrap_or(0);
        let (slots, stride) = match widest {
            0..=3 => (3, 4),
            4 => (4, 4),
            _ => (8, 8),
        };
        let mut count = [0u8; ROWS];
        let mut actions = [[0u8; ACTIONS]; ROWS];
        let mut slot_of = [[NO_SLOT; ACTIONS]; ROWS];
        let mut dead_end = [false; ROWS];
        let mut start_from = [[ACTIONS as u8; ACTIONS]; ACTING_STATES];
        for s in 0..ACTING_STATES {
            count[s] = t.count[s] as u8;
            dead_end[s] = t.count[s] == 0;
            let n = (t.count[s] as usize).max(1);
            actions[s][..n].copy_from_slice(&t.actions[s][..n]);
            start_from[s][..n].copy_from_slice(&t.actions[s][..n]);
            for (j, &a) in actions[s][..n].iter().enumerate() {
                slot_of[s][a as usize] = j as u8;
            }
        }
        let advice = t.advice.as_ref();
        let slot = |table: &[u8; TABLE_STATES], s: usize| -> u32 {
            let a = table[s];
            let j = slot_of[s][a as usize & 7];
            assert!(
                j != NO_SLOT,
                "the trainer advises action {a} in state {s}, which is not allowed there"
            );
            j as u32
        };
        let kind_of = |s: usize| match s as u8 {
            FINAL => 1,
            FAILED => 2,
            _ if s >= ROWS || t.stop[s] => 3,
            _ => 0,
        };
        let mut props = StateTable([0; TABLE]);
        let mut next = [StateTable([0; TABLE]); 2];
        for s in 0..TABLE {
            let kind = kind_of(s);
            let choice = if kind == 0 { s } else { INITIAL as usize };
            let mut word = kind;
            if kind == 2 && t.failure_q.is_some() {
                word |= prop::FAILURE_Q;
            }
            if let Some(a) = advice.filter(|_| kind == 0) {
                word |= slot(&a.best, choice) << prop::BEST_SHIFT;
                word |= slot(&a.worst, choice) << prop::WORST_SHIFT;
                if a.important[choice] {
                    word |= prop::IMPORTANT;
                }
            }
            word |= (count[choice] as u32) << prop::COUNT_SHIFT;
            word |= ((choice * stride) as u32) << prop::ROW_SHIFT;
            props.0[s] = word;
            for j in 0..(count[choice] as usize).max(1) {
                let to = t.next[choice * ACTIONS + actions[choice][j] as usize];
                assert!(
                    to as usize != choice,
                    "a pair that leads to its own state breaks the kernels' update"
                );
                let stops = if kind_of(to as usize) == 0 {
                    0
                } else {
                    next::STOPS
                };
                next[j / 4].0[s] |= (to as u32 | stops) << (8 * (j % 4));
            }
        }
        let facts = StateFacts(std::array::from_fn(|s| {
            [props.0[s], next[0].0[s], next[1].0[s], 0]
        }));
        let mut reward = [0f32; 8];
        for (i, r) in reward.iter_mut().enumerate() {
            *r = match i as u32 & prop::KIND {
                1 => task::reward(FINAL),
                2 => task::reward(FAILED),
                _ => task::reward(INITIAL),
            };
        }
        let advice = advice.map(|a| {
            let mut feedback: Vec<u32> = a.feedback.iter().map(|&c| Coin::new(c).last).collect();
            feedback.push(0);
            let on: Vec<bool> = a.feedback.iter().map(|&c| Coin::new(c).on).collect();
            let until = on.iter().position(|&on| !on).unwrap_or(on.len());
            assert!(
                on[until..].iter().all(|&on| !on),
                "the feedback probability L never grows again once it is 0"
            );
            let coins: Vec<Coin> = a.feedback.iter().map(|&c| Coin::new(c)).collect();
            let paper = a.strategy == Strategy::Random && a.budget.is_none() && !a.draws_z;
            let teaching = (!paper).then(|| TeachingLayout {
                strategy: a.strategy,
                budget: a.budget.map(|b| {
                    u32::try_from(b).expect("Experiment::batch_supported bounds the budget")
                }),
                ask_threshold: a.ask_threshold,
                follow: Coin::new(a.follow),
                bad_random: a.bad_random,
            });
            AdviceLayout {
                teaching,
                draws_z: a.draws_z,
                feedback_constant: coins.windows(2).all(|w| w[0] == w[1]).then(|| coins[0]),
                feedback,
                feedback_until: until as u32,
                consistency: Coin::new(a.consistency),
                ln_ratio: a.ln_ratio,
            }
        });
        let rule = Rule::new(t.exploration);
        let mut vdbe_d = StateTable([0; TABLE]);
        let mut vdbe_omd = StateTable([0; TABLE]);
        let mut advise_base = StateTable([0; TABLE]);
        let mut advise_top = StateTable([0; TABLE]);
        for (s, &n) in count.iter().enumerate().take(ACTING_STATES) {
            let (d, omd) = explore::vdbe_weights(n as usize);
            (vdbe_d.0[s], vdbe_omd.0[s]) = (d.to_bits(), omd.to_bits());
            let (base, top) = explore::egreedy_base_top(rule.epsilon, n as usize);
            (advise_base.0[s], advise_top.0[s]) = (base.to_bits(), top.to_bits());
        }
        let mut layout = Layout {
            slots,
            stride,
            props,
            next,
            facts,
            rule,
            vdbe_d,
            vdbe_omd,
            advise_base,
            advise_top,
            count,
            actions,
            slot_of,
            start_from,
            dead_end,
            reward,
            explore: Coin::new(t.explore),
            alpha: t.alpha,
            gamma: t.gamma,
            failure_q: t.failure_q.unwrap_or(0.0),
            q_learning: t.update == Update::QLearning,
            q_init_max: t.q_init_max,
            max_steps: t.max_steps,
            episodes: t.episodes,
            block_episodes: BLOCK as u32,
            seed: t.seed,
            advice,
        };
        layout.block_episodes = 1 + (BLOCK as u32 - 1) / layout.shortest_episode();
        layout
    }

    /// The fewest steps an episode can take: from the initial state over allowed actions (a
    /// lane may take any of them) to a stop state, or `max_steps` (the episode is truncated)
    /// when that is fewer. At least 1.
    pub fn shortest_episode(&self) -> u32 {
        let mut seen = [false; ROWS];
        seen[INITIAL as usize] = true;
        let mut level = vec![INITIAL as usize];
        let mut depth = 0;
        while !level.is_empty() && depth < self.max_steps {
            depth += 1;
            let mut next = Vec::new();
            for &s in &level {
                for slot in 0..(self.count[s] as usize).max(1) {
                    let to = self.next_of(s, slot) as usize;
                    if self.props.0[to] & prop::KIND != 0 {
                        return depth;
                    }
                    if to < ROWS && !std::mem::replace(&mut seen[to], true) {
                        next.push(to);
                    }
                }
            }
            level = next;
        }
        self.max_steps.max(1)
    }

    /// Floats of one lane's table.
    pub fn table_len(&self) -> usize {
        ROWS * self.stride
    }

    /// Draws per action choice: `x`, `y` with a trainer, `z` when its strategy needs it.
    pub fn draws_per_choice(&self) -> usize {
        1 + self.advice.as_ref().map_or(0, |a| 1 + a.draws_z as usize)
    }

    /// A new run's tables (the schedule's rule 1) from the `PAIRS` values of its first draws
    /// (`initial_q`, in draw order; `Simd::draw_tables`): `initial` as the reference keeps it
    /// (`FULL` values, dead-end rows 0), `q` compact (the allowed actions' values in their
    /// slots, −∞ after them).
    pub fn set_tables(&self, values: &[f32], initial: &mut [f32], q: &mut [f32]) {
        let w = self.stride;
        let (values, initial, q) = (&values[..PAIRS], &mut initial[..FULL], &mut q[..ROWS * w]);
        initial[PAIRS..].fill(0.0);
        q[ACTING_STATES * w..].fill(0.0);
        let rows = values
            .chunks_exact(ACTIONS)
            .zip(initial.chunks_exact_mut(ACTIONS));
        for (s, ((drawn, full), compact)) in rows.zip(q.chunks_exact_mut(w)).enumerate() {
            // The row, and −∞ after it for the compact row's unused slots.
            let mut row = [f32::NEG_INFINITY; 2 * ACTIONS];
            if self.dead_end[s] {
                row[..ACTIONS].fill(0.0);
            } else {
                row[..ACTIONS].copy_from_slice(drawn);
            }
            full.copy_from_slice(&row[..ACTIONS]);
            for (slot, &a) in compact.iter_mut().zip(&self.start_from[s]) {
                *slot = row[a as usize % (2 * ACTIONS)];
            }
        }
    }

    /// A run's final table as the reference keeps it (`FULL` values): its initial table with
    /// the slots' values in their actions (the actions not allowed were never updated).
    pub fn full_table(&self, initial: &[f32], q: &[f32], out: &mut [f32]) {
        let w = self.stride;
        out[..FULL].copy_from_slice(&initial[..FULL]);
        for s in 0..ACTING_STATES {
            for j in 0..(self.count[s] as usize).max(1) {
                out[s * ACTIONS + self.actions[s][j] as usize] = q[s * w + j];
            }
        }
    }

    /// Whether some allowed action of the initial state enters a stop state.
    pub fn initial_may_stop(&self) -> bool {
        (0..(self.count[INITIAL as usize] as usize).max(1))
            .any(|j| self.props.0[self.initial_next(j) as usize] & prop::KIND != 0)
    }

    /// The state slot `slot` of the initial state leads to.
    pub fn initial_next(&self, slot: usize) -> u32 {
        self.next_of(INITIAL as usize, slot)
    }

    /// The state slot `slot` of state `s` leads to.
    fn next_of(&self, s: usize, slot: usize) -> u32 {
        self.next[slot / 4].0[s] >> (8 * (slot % 4)) & next::STATE
    }

    /// Advise's ln((1 − Ĉ) / Ĉ) when the teacher critiques (`Strategy::Advise`).
    pub fn advise(&self) -> Option<f32> {
        let a = self.advice.as_ref()?;
        (a.teaching?.strategy == Strategy::Advise).then_some(a.ln_ratio)
    }

    /// The exploration rule, as the kernels step it.
    pub fn exploration(&self) -> Explore {
        match self.rule.exploration {
            Exploration::EGreedy { .. } => Explore::EGreedy,
            Exploration::Softmax { .. } => Explore::Softmax,
            Exploration::Vdbe { .. } => Explore::Vdbe,
            Exploration::VdbeSoftmax { .. } => Explore::VdbeSoftmax,
        }
    }

    /// The slot of an episode's first action in the initial state (rule 2), from draw `x`, the
    /// row of the initial state, (VDBE) its ε and (Advise) its labels Δ.
    pub fn first_choice(&self, row: &[f32], epsilon: f32, labels: &[i32], x: u64) -> usize {
        let n = (self.count[INITIAL as usize] as usize).max(1);
        let explore_row = explore::Row {
            values: &row[..n],
            actions: &self.actions[INITIAL as usize][..n],
        };
        if let Some(ln_ratio) = self.advise() {
            let base_top = explore::egreedy_base_top(self.rule.epsilon, n);
            let labels = &labels[..n];
            return explore::advise_choose(
                &self.rule,
                explore_row,
                epsilon,
                base_top,
                labels,
                ln_ratio,
                x,
            );
        }
        if self.exploration() != Explore::EGreedy {
            return explore::choose(&self.rule, explore_row, epsilon, x);
        }
        if self.explore.hits(high(x)) {
            return pick_index(low(x), self.count[INITIAL as usize] as u32) as usize;
        }
        let mut best = 0;
        for j in 1..self.slots {
            if row[j] > row[best] {
                best = j;
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::affordances::Affordances;
    use crate::engine::Method;
    use crate::engine::initial_q;
    use crate::params::ExperimentSpec;
    use crate::rng::{run_stream_words, xoshiro_next};

    fn layout(method: Method, masks: Affordances) -> Layout {
        let exp = ExperimentSpec {
            method,
            ..Default::default()
        }
        .build(masks, None)
        .unwrap();
        Layout::new(&Tables::new(&exp))
    }

    #[test]
    fn coins_decide_as_chances_do() {
        for p in [0.0, 1e-12, 0.1, 0.5, 0.999_999_999_9, 1.0] {
            let chance = Chance::new(p);
            let coin = Coin::new(chance);
            let t = chance.threshold().min(u32::MAX as u64) as u32;
            for bits in [0, 1, t.saturating_sub(1), t, t.saturating_add(1), u32::MAX] {
                assert_eq!(coin.hits(bits), chance.hits(bits), "p {p} bits {bits}");
            }
        }
    }

    #[test]
    fn the_shortest_episode_is_the_fewest_steps_to_a_stop_by_the_task() {
        // Breadth first over the task's own transitions and the allowed actions.
        let fewest = |allowed: &dyn Fn(u8) -> Vec<u8>, stops: &[u8]| {
            let (mut level, mut seen) = (vec![INITIAL], vec![INITIAL]);
            for depth in 1.. {
                let mut next = Vec::new();
                for &s in &level {
                    for a in allowed(s) {
                        let to = task::next_state(s, a);
                        if task::is_terminal(to) || stops.contains(&to) {
                            return depth;
                        }
                        if !seen.contains(&to) {
                            seen.push(to);
                            next.push(to);
                        }
                    }
                }
                level = next;
            }
            unreachable!()
        };
        let oracle = Affordances::oracle();
        let afforded = |s: u8| oracle.actions(s).collect::<Vec<_>>();
        let aff = fewest(&afforded, &oracle.dead_ends());
        let rl = fewest(&|_| (0..ACTIONS as u8).collect(), &[]);
        // The oracle's sets keep every episode from failing: it ends by cleaning the table.
        assert!(
            rl < aff && aff <= task::PAPER_EPISODE.len() as u32,
            "{rl} {aff}"
        );
        for (method, want) in [(Method::Aff, aff), (Method::Rl, rl)] {
            let layout = layout(method, Affordances::oracle());
            assert_eq!(layout.shortest_episode(), want, "{method:?}");
            assert_eq!(layout.block_episodes, 1 + (BLOCK as u32 - 1) / want);
        }
    }

    #[test]
    fn rows_are_as_wide_as_the_widest_set() {
        let oracle = layout(Method::Aff, Affordances::oracle());
        assert_eq!((oracle.slots, oracle.stride), (3, 4));
        let rl = layout(Method::Rl, Affordances::oracle());
        assert_eq!((rl.slots, rl.stride), (8, 8));
        let mut masks = crate::task::ORACLE_MASKS;
        masks[7] = 0b0111_1011;
        let wide = layout(Method::Aff, Affordances::from_masks(masks));
        assert_eq!((wide.slots, wide.stride), (8, 8));
        masks[7] = 0b0111_1000;
        assert_eq!(layout(Method::Aff, Affordances::from_masks(masks)).slots, 4);
    }

    #[test]
    fn the_state_tables_say_where_each_pair_leads() {
        for l in [
            layout(Method::Aff, Affordances::oracle()),
            layout(Method::Rl, Affordances::oracle()),
        ] {
            for s in 0..ROWS {
                let word = l.props.0[s];
                let stops = s >= ACTING_STATES || l.dead_end[s];
                assert_eq!(word & prop::KIND != 0, stops, "state {s}");
                let choice = if stops { 0 } else { s };
                assert_eq!(
                    (word >> prop::ROW_SHIFT & prop::ROW_BITS) as usize,
                    choice * l.stride
                );
                assert_eq!(word >> prop::COUNT_SHIFT, l.count[choice] as u32);
                for j in 0..l.count[choice] as usize {
                    let byte = l.next[j / 4].0[s] >> (8 * (j % 4)) & 0xff;
                    let to = task::next_state(choice as u8, l.actions[choice][j]);
                    assert_eq!(byte & next::STATE, to as u32);
                    let to_stops = l.props.0[to as usize] & prop::KIND != 0;
                    assert_eq!(byte & next::STOPS != 0, to_stops, "state {s}, slot {j}");
                }
            }
            assert_eq!(l.props.0[FINAL as usize] & prop::KIND, 1);
            assert_eq!(l.props.0[FAILED as usize] & prop::KIND, 2);
        }
    }

    #[test]
    fn the_full_table_puts_every_slot_back_in_its_action() {
        let mut masks = crate::task::ORACLE_MASKS;
        masks[9] = 0;
        let l = layout(Method::Aff, Affordances::from_masks(masks));
        let mut words = run_stream_words(l.seed, 3);
        let mut q = vec![0f32; l.table_len()];
        let mut initial = vec![0f32; FULL];
        let values: Vec<f32> = (0..PAIRS)
            .map(|_| initial_q(xoshiro_next(&mut words), l.q_init_max))
            .collect();
        l.set_tables(&values, &mut initial, &mut q);
        let mut out = vec![0f32; FULL];
        l.full_table(&initial, &q, &mut out);
        let mut words = run_stream_words(l.seed, 3);
        for s in 0..ACTING_STATES {
            for a in 0..ACTIONS {
                let drawn = initial_q(xoshiro_next(&mut words), l.q_init_max);
                let expected = if s == 9 { 0.0 } else { drawn };
                assert_eq!(out[s * ACTIONS + a], expected, "state {s} action {a}");
            }
        }
        assert!(
            q[9 * l.stride + 1..10 * l.stride]
                .iter()
                .all(|&v| v == f32::NEG_INFINITY)
        );
    }
}
