//! irlab: interactive reinforcement-learning experiments on the table-cleaning task of SPEC.md.
//!
//! Layers, from the bottom: `task` (the environment), `rng` (streams and random decisions),
//! `engine` (SARSA in a scalar reference and a struct-of-arrays batch engine), `results`
//! (exact aggregation), `trainer`, `affordances`, `mlp` and `learned` (the inputs of the
//! methods), `inputs` (which trainer and affordances, with provenance), `params` (the one place
//! parameters are checked), `fileformat` and `output` (files in and out), `sweep`, `ipc` and
//! `advisor` (the sweep server over shared memory), `slurm` (a sweep as a Slurm job array), `advice` (external advisors), `reproduce`
//! (the paper's experiments, figures and report), `bench` (throughput), and `cli` on top.

pub mod advice;
pub mod advisor;
pub mod affordances;
pub mod bench;
pub mod cli;
pub mod engine;
pub mod error;
pub mod estimate;
pub mod fileformat;
pub mod inputs;
pub mod ipc;
pub mod learned;
pub mod limits;
pub mod mlp;
pub mod output;
pub mod params;
pub mod progress;
pub mod reproduce;
pub mod results;
pub mod rng;
pub mod slurm;
pub mod study;
pub mod sweep;
pub mod task;
pub mod trainer;
