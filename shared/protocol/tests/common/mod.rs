//! The helpers of the acceptance tests: the workspace's test helpers of `tests/src/`
//! ([`files`]: shipped data, scratch directories, scenario copies and edits; [`inproc`]:
//! in-process runs and their summaries), compiled here as modules of this crate's tests so
//! that they exist once and these tests need no process harness.

#![allow(dead_code)]
// Not every test uses both helper modules.
#![allow(unused_imports)]

#[path = "../../../../tests/src/files.rs"]
mod files;
#[path = "../../../../tests/src/inproc.rs"]
mod inproc;

pub use files::*;
pub use inproc::*;
