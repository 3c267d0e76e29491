//! robosync-link: how the leader's state travels to the followers.
#![deny(missing_docs)]

pub mod channel;
pub mod frame;
pub mod keys;
pub mod replay;
