//! Every type that crosses a boundary of irlab: files it writes and reads (`files`), the rows of
//! its CSV outputs (`rows`), the manifests that record how results were made (`manifest`), and the
//! shared-memory messages between its processes (`ipc`), and the advice protocol external
//! advisors speak (`advice`).
//! The task, the random streams and the engines do not see these types; the edges convert
//! (only `engine::external`, which asks advisors, speaks the advice records directly).

pub mod advice;
pub mod files;
pub mod ipc;
pub mod manifest;
pub mod rows;
