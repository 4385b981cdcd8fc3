//! The table-cleaning task for agents written in Python: the transition, reward and affordance
//! tables of `irlab::task` and `irlab::inputs`, and `VectorCore`, which steps many
//! environments in one call (the Gymnasium vector environment's engine).
//!
//! States are Table II numbers, 0..=46 (46 the failed state); actions Table III codes.

use irlab::inputs::{self, AffordanceChoice};
use irlab::task::{self, ACTING_STATES, ACTIONS, FAILED, FINAL, Held, INITIAL, Place, Side};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyByteArray, PyBytes, PyDict};

/// Observations: the 46 regular states and the failed state.
pub const OBSERVATIONS: usize = task::REGULAR_STATES + 1;

/// The next state of every (state, action), states 0..=46 (the final and failed states lead
/// to themselves; an episode ends there), as 47 × 8 bytes.
fn next_table() -> Vec<u8> {
    let mut next = vec![0u8; OBSERVATIONS * ACTIONS];
    for s in 0..OBSERVATIONS {
        for a in 0..ACTIONS {
            next[s * ACTIONS + a] = if s < ACTING_STATES {
                task::next_state(s as u8, a as u8)
            } else {
                s as u8
            };
        }
    }
    next
}

/// The reward of entering `state` as the decimal SPEC §1 gives (−0.01, not the f32 nearest to
/// it widened: the engines learn in f32, a Python agent in f64).
fn reward(state: u8) -> f64 {
    task::reward(state)
        .to_string()
        .parse()
        .expect("a float's text reads back")
}

/// Affordance masks for states 0..=46 (none in the final and failed states), by name:
/// `oracle`, `learned` or a model file (relative to the current directory).
fn masks_of(py: Python<'_>, affordances: &str) -> PyResult<[u8; OBSERVATIONS]> {
    let cwd = std::env::current_dir().map_err(|e| PyValueError::new_err(e.to_string()))?;
    let choice = AffordanceChoice::parse(affordances, &cwd);
    let resolved = py
        .detach(|| inputs::resolve_affordances(&choice))
        .map_err(|e| PyValueError::new_err(format!("affordances = {affordances}: {e}")))?;
    let mut masks = [0u8; OBSERVATIONS];
    masks[..ACTING_STATES].copy_from_slice(resolved.affordances.masks());
    Ok(masks)
}

type Tables<'py> = (Bound<'py, PyBytes>, Vec<f64>, Option<Bound<'py, PyBytes>>);

/// `tables(affordances)`: `(next, reward, masks)` — the next states (47 × 8 bytes), the reward
/// of entering each state (47 floats), and the masks (47 bytes, or None without affordances).
#[pyfunction]
#[pyo3(signature = (affordances=None))]
fn tables<'py>(py: Python<'py>, affordances: Option<&str>) -> PyResult<Tables<'py>> {
    let rewards = (0..OBSERVATIONS as u8).map(reward).collect();
    let masks = match affordances {
        Some(name) => Some(PyBytes::new(py, &masks_of(py, name)?)),
        None => None,
    };
    Ok((PyBytes::new(py, &next_table()), rewards, masks))
}

/// `state_info(state)`: the state in words and its variables (an empty dict for the failed
/// state).
#[pyfunction]
fn state_info<'py>(py: Python<'py>, state: u8) -> PyResult<(String, Bound<'py, PyDict>)> {
    if state as usize >= OBSERVATIONS {
        return Err(PyValueError::new_err(format!(
            "state = {state}: states are 0..={FAILED}"
        )));
    }
    let variables = PyDict::new(py);
    if let Some(s) = task::situation(state) {
        let side = |s: Side| match s {
            Side::Left => "left",
            Side::Right => "right",
        };
        variables.set_item("left_side", if s.left_clean { "clean" } else { "dirty" })?;
        variables.set_item("right_side", if s.right_clean { "clean" } else { "dirty" })?;
        variables.set_item(
            "cup",
            match (s.held, s.cup) {
                (Held::Cup, _) => "hand",
                (_, Some(c)) => side(c),
                (_, None) => "away",
            },
        )?;
        variables.set_item(
            "hand",
            match s.hand {
                Place::Home => "home",
                Place::Side(c) => side(c),
            },
        )?;
        variables.set_item(
            "held",
            match s.held {
                Held::Free => "free",
                Held::Sponge => "sponge",
                Held::Cup => "cup",
            },
        )?;
    }
    Ok((task::describe_state(state), variables))
}

/// Action names by Table III code.
#[pyfunction]
fn action_names() -> Vec<&'static str> {
    task::Action::ALL.iter().map(|a| a.name()).collect()
}

/// Many environments stepped together. Autoreset as Gymnasium's vector environments do by
/// default (next step): the step after an episode ends resets that environment, ignoring its
/// action, and reports reward 0, not terminated, not truncated.
#[pyclass(module = "irlab._native")]
struct VectorCore {
    next: Vec<u8>,
    masks: Option<[u8; OBSERVATIONS]>,
    max_steps: Option<u32>,
    states: Vec<u8>,
    steps: Vec<u32>,
    ended: Vec<bool>,
}

#[pymethods]
impl VectorCore {
    /// `affordances` names them (`oracle`, `learned`, a model file); `masks` gives them
    /// instead, one bit mask per state (47 bytes).
    #[new]
    #[pyo3(signature = (num_envs, affordances=None, max_episode_steps=None, masks=None))]
    fn new(
        py: Python<'_>,
        num_envs: usize,
        affordances: Option<&str>,
        max_episode_steps: Option<u32>,
        masks: Option<Vec<u8>>,
    ) -> PyResult<VectorCore> {
        if num_envs == 0 {
            return Err(PyValueError::new_err("num_envs = 0: must be at least 1"));
        }
        if max_episode_steps == Some(0) {
            return Err(PyValueError::new_err(
                "max_episode_steps = 0: must be at least 1",
            ));
        }
        Ok(VectorCore {
            next: next_table(),
            masks: match (affordances, masks) {
                (Some(name), None) => Some(masks_of(py, name)?),
                (None, Some(given)) => Some(given.try_into().map_err(|given: Vec<u8>| {
                    PyValueError::new_err(format!(
                        "masks: {} bytes, expected one per state ({OBSERVATIONS})",
                        given.len()
                    ))
                })?),
                (None, None) => None,
                (Some(_), Some(_)) => {
                    return Err(PyValueError::new_err("give affordances or masks, not both"));
                }
            },
            max_steps: max_episode_steps,
            states: vec![INITIAL; num_envs],
            steps: vec![0; num_envs],
            ended: vec![false; num_envs],
        })
    }

    /// Puts every environment in the initial state; returns the observations (i64 bytes).
    fn reset<'py>(&mut self, py: Python<'py>) -> Bound<'py, PyByteArray> {
        self.states.fill(INITIAL);
        self.steps.fill(0);
        self.ended.fill(false);
        self.observations(py)
    }

    /// One step of every environment; `actions` are i64 bytes, one per environment. Returns
    /// observations (i64), rewards (f64), terminated and truncated (bool bytes).
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &[u8],
    ) -> PyResult<(
        Bound<'py, PyByteArray>,
        Bound<'py, PyByteArray>,
        Bound<'py, PyByteArray>,
        Bound<'py, PyByteArray>,
    )> {
        let n = self.states.len();
        if actions.len() != n * 8 {
            return Err(PyValueError::new_err(format!(
                "actions: {} bytes for {n} environments (one int64 each)",
                actions.len()
            )));
        }
        let mut rewards = vec![0f64; n];
        let mut terminated = vec![0u8; n];
        let mut truncated = vec![0u8; n];
        for (i, chunk) in actions.chunks_exact(8).enumerate() {
            if self.ended[i] {
                self.states[i] = INITIAL;
                self.steps[i] = 0;
                self.ended[i] = false;
                continue;
            }
            let action = i64::from_ne_bytes(chunk.try_into().expect("8 bytes"));
            if !(0..ACTIONS as i64).contains(&action) {
                return Err(PyValueError::new_err(format!(
                    "actions[{i}] = {action}: actions are 0..{}",
                    ACTIONS - 1
                )));
            }
            let next = self.next[self.states[i] as usize * ACTIONS + action as usize];
            self.states[i] = next;
            self.steps[i] += 1;
            rewards[i] = reward(next);
            let end = next == FINAL || next == FAILED;
            // A state with no afforded action ends the episode as irlab ends it: truncated.
            let dead_end = !end && self.masks.is_some_and(|m| m[next as usize] == 0);
            let capped = self.max_steps.is_some_and(|m| self.steps[i] >= m);
            terminated[i] = end as u8;
            // As Gymnasium's TimeLimit: the cap truncates even the step that terminates.
            truncated[i] = (dead_end || capped) as u8;
            self.ended[i] = end || dead_end || capped;
        }
        let f64_bytes: Vec<u8> = rewards.iter().flat_map(|r| r.to_ne_bytes()).collect();
        Ok((
            self.observations(py),
            PyByteArray::new(py, &f64_bytes),
            PyByteArray::new(py, &terminated),
            PyByteArray::new(py, &truncated),
        ))
    }

    /// The afforded actions of every environment's state, `num_envs × 8` bytes of 0 and 1;
    /// None without affordances.
    fn action_masks<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyByteArray>> {
        let masks = self.masks?;
        let mut out = vec![0u8; self.states.len() * ACTIONS];
        for (i, &s) in self.states.iter().enumerate() {
            for a in 0..ACTIONS {
                out[i * ACTIONS + a] = masks[s as usize] >> a & 1;
            }
        }
        Some(PyByteArray::new(py, &out))
    }
}

impl VectorCore {
    fn observations<'py>(&self, py: Python<'py>) -> Bound<'py, PyByteArray> {
        let bytes: Vec<u8> = self
            .states
            .iter()
            .flat_map(|&s| (s as i64).to_ne_bytes())
            .collect();
        PyByteArray::new(py, &bytes)
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("OBSERVATIONS", OBSERVATIONS)?;
    m.add("ACTIONS", ACTIONS)?;
    m.add("FINAL", FINAL)?;
    m.add("FAILED", FAILED)?;
    m.add_function(wrap_pyfunction!(tables, m)?)?;
    m.add_function(wrap_pyfunction!(state_info, m)?)?;
    m.add_function(wrap_pyfunction!(action_names, m)?)?;
    m.add_class::<VectorCore>()
}
