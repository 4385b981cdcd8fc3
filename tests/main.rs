//! End-to-end and cross-implementation tests; one test binary with a module per area.

mod advice;
mod cli;
mod common;
mod engines;
mod hardening;
mod learned;
mod learning;
mod python;
mod reproduce;
mod shards;
mod slurm;
mod study;
mod sweep;
mod teaching;
