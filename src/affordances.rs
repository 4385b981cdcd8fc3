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

    /// Number of afforded (state, action) pairs.
    pub fn afforded_pairs(&self) -> u32 {
        self.masks.iter().map(|m| m.count_ones()).sum()
    }
}
