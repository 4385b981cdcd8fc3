//! Contextual affordances as the engines see them: for every acting state, the set A_s of
//! actions the agent may choose from. Where the sets come from — the task's own rules or a
//! learned model — is decided at the edge; the engines only read the masks.

use crate::task::{ACTING_STATES, ACTIONS, ORACLE_MASKS};

/// A_s for every acting state, as bit masks over the Table III codes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Affordances {
    masks: [u8; ACTING_STATES],
}

impl Affordances {
    /// The task's own affordances: exactly the actions that do not fail.
    pub const fn oracle() -> Affordances {
        Affordances {
            masks: ORACLE_MASKS,
        }
    }

    pub const fn from_masks(masks: [u8; ACTING_STATES]) -> Affordances {
        Affordances { masks }
    }

    pub const fn masks(&self) -> &[u8; ACTING_STATES] {
        &self.masks
    }

    /// The mask of acting state `state`.
    pub const fn mask(&self, state: u8) -> u8 {
        self.masks[state as usize]
    }

    pub const fn is_afforded(&self, state: u8, action: u8) -> bool {
        self.masks[state as usize] >> action & 1 == 1
    }

    /// The afforded actions of `state` in code order.
    pub fn actions(&self, state: u8) -> impl Iterator<Item = u8> + '_ {
        (0..ACTIONS as u8).filter(move |&a| self.is_afforded(state, a))
    }

    /// Acting states with no afforded action at all: reaching one ends the episode as truncated.
    pub fn dead_ends(&self) -> Vec<u8> {
        (0..ACTING_STATES as u8)
            .filter(|&s| self.masks[s as usize] == 0)
            .collect()
    }

    /// Where these affordances and the task's rules disagree: the pairs afforded here that
    /// fail in the task, and the pairs forbidden here that work.
    pub fn disagreement_with_task(&self) -> (u32, u32) {
        let truth = Affordances::oracle();
        (0..ACTING_STATES as u8)
            .map(|s| (self.mask(s), truth.mask(s)))
            .fold((0, 0), |(failing, working), (m, t)| {
                (
                    failing + (m & !t).count_ones(),
                    working + (t & !m).count_ones(),
                )
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disagreement_with_task_counts_both_kinds_of_mistake() {
        assert_eq!(Affordances::oracle().disagreement_with_task(), (0, 0));
        let mut masks = ORACLE_MASKS;
        let failing = (0..ACTIONS as u8)
            .find(|&a| masks[0] >> a & 1 == 0)
            .unwrap();
        masks[0] |= 1 << failing;
        let working = masks[1].trailing_zeros();
        masks[1] &= !(1 << working);
        assert_eq!(
            Affordances::from_masks(masks).disagreement_with_task(),
            (1, 1)
        );
    }
}
