//! Every type that crosses a boundary of irlab: files it writes and reads (`files`), the rows of
//! its CSV outputs (`rows`), the manifests that record how results were made (`manifest`), and the
//! shared-memory messages between its processes (`ipc`), and the advice protocol external
//! advisors speak (`advice`).
//! The simulation core never sees these types; it converts at the edge.

pub mod advice;
pub mod files;
pub mod ipc;
pub mod manifest;
pub mod rows;
