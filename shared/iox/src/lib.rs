//! dptco over iceoryx2: the same-host transport of the round protocol (zero-copy shared
//! memory), and where a run's processes are placed ([`placement`]).

pub mod ipc;
pub mod placement;
