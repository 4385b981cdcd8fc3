//! Every type that crosses a boundary of irlab: files it writes and reads (`files`), the rows of
//! its CSV outputs (`rows`), and the manifests that record how results were made (`manifest`).
//! The simulation core never sees these types; it converts at the edge.

pub mod files;
pub mod manifest;
pub mod rows;
