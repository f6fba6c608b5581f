//! Fixed-layout messages exchanged between the clock coordinator and the agent processes.
//!
//! Three kinds of message cross a process boundary in every run:
//!
//! * [`WireTick`]: coordinator -> every agent, the clock of a lockstep round;
//! * [`Done`]: every agent -> coordinator, the end of a round (and the start-up handshake);
//! * an agent's estimate vector `varpi` as an `[f64]` slice of the run's dimension, preceded by
//!   an [`EstimateHeader`], from an agent to its graph neighbours.
//!
//! In the masked privacy mode (`dptco-privacy`'s `masks`) a fourth one does, once per agent before the
//! first tick: [`PublicKey`], an agent's X25519 public key, to its graph neighbours.
//!
//! Every type is `#[repr(C)]`, has no padding bytes (checked at compile time) and carries a
//! stable `type_name`, so that independently built binaries agree on the layout. Apart from the
//! `varpi` slice and the public key, the fields hold only round bookkeeping: tick timing, round
//! tags, agent indices, message kinds and status codes, and, with error-controlled ticks, one
//! error norm per agent and tick ([`Done::error_norm`]). No type has room for objective data
//! (cost parameters, gradients, local constraints); keep it that way, it is a privacy
//! requirement.
//!
//! Between hosts the same types travel inside an [`crate::envelope`]: an explicit, versioned postcard
//! encoding, never a native memory layout.

use crate::tag::Tag;
use dptco_engine::clock::Tick;
use dptco_engine::engine::EngineError;
use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// What a [`WireTick`] asks the agents to do, stored in [`WireTick::kind`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum TickKind {
    /// Run the round `(k, stage)` described by the tick.
    Run = 0,
    /// The run ended normally: leave the round loop.
    Stop = 1,
    /// The run was aborted (an agent failed, died or timed out): leave at once.
    Abort = 2,
    /// Start-up barrier: every agent is connected, agents may publish their initial estimate.
    /// Consumed by the transport during start-up, never handed to the round loop.
    Connected = 3,
    /// Run every stage of tick `k` (the per-tick protocol): each agent computes stage `j` once
    /// its neighbours' estimates tagged `(k, j)` are in, and reports once, tagged
    /// `(k, stage)` with `stage` the tick's last stage.
    RunTick = 4,
}

impl TickKind {
    /// Decodes a raw [`WireTick::kind`] value; `None` for an unknown value.
    pub fn from_u32(value: u32) -> Option<Self> {
        match value {
            0 => Some(Self::Run),
            1 => Some(Self::Stop),
            2 => Some(Self::Abort),
            3 => Some(Self::Connected),
            4 => Some(Self::RunTick),
            _ => None,
        }
    }
}

/// One tick of the coordinator's clock, broadcast to every agent.
///
/// The tick covers the time interval `[t, t_next]`; `s` is the natural-clock value at `t`, `h`
/// the step in `s` over the tick and `mu` the value `mu(t)`. Round `(k, stage)` is the tag that
/// agents use for the estimates they read during this tick.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("dptco.wire.Tick.v1")]
pub struct WireTick {
    /// Raw [`TickKind`] value.
    pub kind: u32,
    /// Stage of the round within iteration `k`.
    pub stage: u32,
    /// Iteration index of the round.
    pub k: u64,
    /// Start time of the tick.
    pub t: f64,
    /// End time of the tick.
    pub t_next: f64,
    /// Natural-clock value at `t`.
    pub s: f64,
    /// Step in natural-clock time over the tick.
    pub h: f64,
    /// Time-varying gain `mu(t)`.
    pub mu: f64,
}

impl WireTick {
    /// A [`TickKind::Stop`] tick sent after the last round `k`.
    pub fn stop(k: u64) -> Self {
        Self::control(TickKind::Stop, k)
    }

    /// A [`TickKind::Abort`] tick sent during or after round `k`.
    pub fn abort(k: u64) -> Self {
        Self::control(TickKind::Abort, k)
    }

    /// A tick of the given kind at iteration `k`, with all timing fields zero.
    pub fn control(kind: TickKind, k: u64) -> Self {
        Self {
            kind: kind as u32,
            k,
            ..Self::default()
        }
    }

    /// The decoded kind; `None` if [`WireTick::kind`] holds an unknown value.
    pub fn kind(&self) -> Option<TickKind> {
        TickKind::from_u32(self.kind)
    }

    /// The [`TickKind::Run`] message of round `(tick.k, stage)`.
    pub fn round(tick: &Tick, stage: u32) -> Self {
        Self {
            kind: TickKind::Run as u32,
            stage,
            k: tick.k,
            t: tick.t,
            t_next: tick.t_next,
            s: tick.s,
            h: tick.h,
            mu: tick.mu,
        }
    }

    /// The [`TickKind::RunTick`] message of every stage of `tick`, the last being `last_stage`.
    pub fn whole_tick(tick: &Tick, last_stage: u32) -> Self {
        Self {
            kind: TickKind::RunTick as u32,
            ..Self::round(tick, last_stage)
        }
    }

    /// The tick this message carries (its timing fields).
    pub fn tick(&self) -> Tick {
        Tick {
            k: self.k,
            t: self.t,
            t_next: self.t_next,
            s: self.s,
            h: self.h,
            mu: self.mu,
        }
    }

    /// The round tag `(k, stage)`.
    pub fn tag(&self) -> Tag {
        Tag::new(self.k, self.stage)
    }
}

/// User header of every estimate sample: the round tag and the sender.
///
/// The payload that follows is the sender's `varpi` of the run's dimension, valid for round
/// `(k, stage)`.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, ZeroCopySend, Serialize, Deserialize,
)]
#[repr(C)]
#[type_name("dptco.wire.EstimateHeader.v1")]
pub struct EstimateHeader {
    /// Iteration index of the round the estimate is valid for.
    pub k: u64,
    /// Stage of that round.
    pub stage: u32,
    /// Index of the sending agent.
    pub agent: u32,
}

impl EstimateHeader {
    /// The round tag `(k, stage)`.
    pub fn tag(&self) -> Tag {
        Tag::new(self.k, self.stage)
    }
}

/// What a [`Done`] message reports, stored in [`Done::kind`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum DoneKind {
    /// The agent finished round `(k, stage)`.
    Round = 0,
    /// Start-up: the agent has opened every service and created every port.
    Hello = 1,
    /// Start-up: the agent has published its initial estimate and waits for the first tick.
    Ready = 2,
    /// The agent saw `Stop` or `Abort` and leaves the run (sent by transports whose
    /// coordinator must keep its end open until every agent has had the message).
    Leaving = 3,
    /// Per-tick protocol: the agent has waited a while for a neighbour's estimate tagged
    /// `(k, stage)`. Only the coordinator's deadline reads it: an agent that is late and not
    /// waiting is named before the agents that wait on it.
    Waiting = 4,
}

impl DoneKind {
    /// Decodes a raw [`Done::kind`] value; `None` for an unknown value.
    pub fn from_u32(value: u32) -> Option<Self> {
        match value {
            0 => Some(Self::Round),
            1 => Some(Self::Hello),
            2 => Some(Self::Ready),
            3 => Some(Self::Leaving),
            4 => Some(Self::Waiting),
            _ => None,
        }
    }
}

/// Message from an agent to the coordinator: a round finished, or a start-up step.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("dptco.wire.Done.v2")]
pub struct Done {
    /// Iteration index of the finished round (0 for start-up messages).
    pub k: u64,
    /// Stage of the finished round (0 for start-up messages).
    pub stage: u32,
    /// Index of the reporting agent.
    pub agent: u32,
    /// [`Done::STATUS_OK`], or a non-zero error code chosen by the agent.
    pub status: u32,
    /// Raw [`DoneKind`] value.
    pub kind: u32,
    /// Error-controlled ticks, at the last stage of a tick: the agent's local error estimate
    /// of the step in its weighted max norm (at most 1: within tolerance), from which the
    /// coordinator accepts or rejects the step. 0 otherwise. A scalar function of the change
    /// of the agent's state over the step (see PRIVACY.md).
    pub error_norm: f64,
}

impl Done {
    /// Status of a round that succeeded.
    pub const STATUS_OK: u32 = 0;
    /// Status of a round whose state became non-finite.
    pub const STATUS_NON_FINITE: u32 = 1;
    /// Status of a round whose local tracking integration failed.
    pub const STATUS_TRACKING: u32 = 2;
    /// Status of a round that failed otherwise.
    pub const STATUS_ERROR: u32 = 3;
    /// Status of a round the agent could not carry out because its transport failed: a sample
    /// it could not authenticate or decode, or a neighbour's estimate that never came.
    pub const STATUS_TRANSPORT: u32 = 4;

    /// The status code an agent reports for an engine failure.
    pub fn status_of(e: &EngineError) -> u32 {
        match e {
            EngineError::NonFinite { .. } => Self::STATUS_NON_FINITE,
            EngineError::Tracking { .. } => Self::STATUS_TRACKING,
            _ => Self::STATUS_ERROR,
        }
    }

    /// What a status code means, for messages.
    pub fn status_text(status: u32) -> &'static str {
        match status {
            Self::STATUS_OK => "success",
            Self::STATUS_NON_FINITE => "a non-finite state",
            Self::STATUS_TRACKING => "a local integration failure",
            Self::STATUS_TRANSPORT => "a transport failure",
            _ => "an error",
        }
    }

    /// The decoded kind; `None` if [`Done::kind`] holds an unknown value.
    pub fn kind(&self) -> Option<DoneKind> {
        DoneKind::from_u32(self.kind)
    }

    /// The round tag `(k, stage)`.
    pub fn tag(&self) -> Tag {
        Tag::new(self.k, self.stage)
    }
}

/// An agent's X25519 public key (masked privacy mode only), sent once on its own key service
/// after the start-up barrier and before the agent announces itself ready. A public key reveals
/// nothing about the agent's objective or its secret key.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, ZeroCopySend, Serialize, Deserialize,
)]
#[repr(C)]
#[type_name("dptco.wire.PublicKey.v1")]
pub struct PublicKey {
    /// Index of the sending agent.
    pub agent: u32,
    /// The X25519 public key (Montgomery u-coordinate, little-endian).
    pub key: [u8; 32],
}

/// One message as it travelled on the wire, decoded with the wire types: what an observer of a
/// run's services sees, and what a recording stores, sample by sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum WireMessage {
    /// A clock tick (`dptco/<run>/clock`).
    Tick(WireTick),
    /// A done report (`dptco/<run>/done`).
    Done(Done),
    /// An estimate (`dptco/<run>/varpi/<agent>`): its header and its `varpi` values.
    Estimate {
        /// Round tag and sender index.
        header: EstimateHeader,
        /// The estimate.
        varpi: Vec<f64>,
    },
    /// A public key (`dptco/<run>/key/<agent>`, masked privacy mode only).
    PublicKey(PublicKey),
}

impl WireMessage {
    /// The index of the agent that sent it; `None` for a tick (the coordinator's).
    pub fn sender(&self) -> Option<u32> {
        match self {
            WireMessage::Tick(_) => None,
            WireMessage::Done(d) => Some(d.agent),
            WireMessage::Estimate { header, .. } => Some(header.agent),
            WireMessage::PublicKey(k) => Some(k.agent),
        }
    }
}

const _: () = assert!(core::mem::size_of::<WireTick>() == 2 * 4 + 8 + 5 * 8);
const _: () = assert!(core::mem::size_of::<PublicKey>() == 4 + 32);
const _: () = assert!(core::mem::size_of::<EstimateHeader>() == 8 + 2 * 4);
const _: () = assert!(core::mem::size_of::<Done>() == 8 + 4 * 4 + 8);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_round_trip() {
        for kind in [
            TickKind::Run,
            TickKind::Stop,
            TickKind::Abort,
            TickKind::Connected,
            TickKind::RunTick,
        ] {
            assert_eq!(TickKind::from_u32(kind as u32), Some(kind));
        }
        for kind in [
            DoneKind::Round,
            DoneKind::Hello,
            DoneKind::Ready,
            DoneKind::Leaving,
            DoneKind::Waiting,
        ] {
            assert_eq!(DoneKind::from_u32(kind as u32), Some(kind));
        }
        assert_eq!(TickKind::from_u32(5), None);
        assert_eq!(DoneKind::from_u32(5), None);
    }

    #[test]
    fn control_ticks_carry_no_timing() {
        let tick = WireTick::abort(7);
        assert_eq!(tick.kind(), Some(TickKind::Abort));
        assert_eq!(tick.k, 7);
        assert_eq!(
            (tick.t, tick.t_next, tick.s, tick.h, tick.mu),
            (0.0, 0.0, 0.0, 0.0, 0.0)
        );
    }

    #[test]
    fn a_round_message_carries_its_tick_unchanged() {
        let tick = Tick {
            k: 12,
            t: 0.25,
            t_next: 0.2625,
            s: 1.5,
            h: 0.125,
            mu: 1.0 / 0.75,
        };
        let msg = WireTick::round(&tick, 3);
        assert_eq!(msg.kind(), Some(TickKind::Run));
        assert_eq!(msg.tick(), tick);
        assert_eq!(msg.tag(), Tag::new(12, 3));
        let whole = WireTick::whole_tick(&tick, 3);
        assert_eq!(whole.kind(), Some(TickKind::RunTick));
        assert_eq!((whole.tick(), whole.tag()), (tick, Tag::new(12, 3)));
    }

    #[test]
    fn status_codes_name_what_failed() {
        let non_finite = EngineError::NonFinite {
            k: 1,
            stage: 0,
            what: "x",
        };
        assert_eq!(Done::status_of(&non_finite), Done::STATUS_NON_FINITE);
        assert_eq!(
            Done::status_text(Done::STATUS_NON_FINITE),
            "a non-finite state"
        );
        assert_eq!(
            Done::status_of(&EngineError::BadStage {
                stage: 9,
                stages: 4
            }),
            Done::STATUS_ERROR
        );
        assert_ne!(Done::STATUS_OK, Done::STATUS_TRACKING);
    }

    #[test]
    fn type_names_are_stable() {
        unsafe {
            assert_eq!(
                <WireTick as ZeroCopySend>::type_name(),
                "dptco.wire.Tick.v1"
            );
            assert_eq!(
                <EstimateHeader as ZeroCopySend>::type_name(),
                "dptco.wire.EstimateHeader.v1"
            );
            assert_eq!(<Done as ZeroCopySend>::type_name(), "dptco.wire.Done.v2");
            assert_eq!(
                <PublicKey as ZeroCopySend>::type_name(),
                "dptco.wire.PublicKey.v1"
            );
        }
    }
}
