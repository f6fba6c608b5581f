//! The envelope: how a wire message crosses a network, between hosts that may have been built
//! apart.
//!
//! ```text
//! "DPTC" | version: u16 LE | body: postcard(NetMessage) | tag: 32 bytes
//! ```
//!
//! The body is [`NetMessage`] in postcard, an explicit and compact encoding (little-endian
//! varints; an `f64` is its 8 IEEE bytes, so values cross unchanged, bit for bit). The
//! version is [`WIRE_VERSION`]; a peer with another version is refused by name before its body
//! is read. The tag is BLAKE3 in keyed mode under the run's [`RunKey`], over the key expression
//! the message was published on and everything before the tag: a message from a process that
//! does not hold the run key, or one replayed on another key expression, does not open.
//!
//! The run key authenticates the run, not an agent within it: a process that holds it can
//! speak for any member (see PRIVACY.md).

use crate::message::{Done, EstimateHeader, PublicKey, WireTick};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The first four bytes of every envelope.
pub const MAGIC: [u8; 4] = *b"DPTC";

/// Version of the envelope and of [`NetMessage`]'s encoding. Bump it on any change to either.
pub const WIRE_VERSION: u16 = 2;

/// Length of the authentication tag at the end of an envelope.
pub const TAG_LEN: usize = 32;

/// Length of a [`RunKey`] in bytes.
pub const RUN_KEY_LEN: usize = 32;

const HEADER_LEN: usize = MAGIC.len() + 2;

/// Every message a networked run carries: the wire types of [`super`], one variant each.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum NetMessage {
    /// The clock, coordinator -> agents.
    Tick(WireTick),
    /// A round's (or a start-up step's) report, agent -> coordinator.
    Done(Done),
    /// An agent's estimate for a round, to the agents that read it.
    Estimate {
        /// Round and sender.
        header: EstimateHeader,
        /// The sender's `varpi`.
        varpi: Vec<f64>,
    },
    /// An agent's public key (masked privacy mode).
    Key(PublicKey),
}

/// The secret shared by the processes of one networked run, which authenticates its messages.
#[derive(Clone, PartialEq, Eq)]
pub struct RunKey([u8; RUN_KEY_LEN]);

impl std::fmt::Debug for RunKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("RunKey(..)")
    }
}

/// A run key that cannot be read.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("a run key is {} hexadecimal digits: {reason}", 2 * RUN_KEY_LEN)]
pub struct RunKeyError {
    /// What is wrong with it.
    pub reason: String,
}

impl RunKey {
    /// The key of these bytes.
    pub fn from_bytes(bytes: [u8; RUN_KEY_LEN]) -> Self {
        RunKey(bytes)
    }

    /// The key written as [`RUN_KEY_LEN`] * 2 hexadecimal digits (surrounding whitespace is
    /// ignored).
    pub fn from_hex(text: &str) -> Result<Self, RunKeyError> {
        let text = text.trim();
        if text.len() != 2 * RUN_KEY_LEN {
            return Err(RunKeyError {
                reason: format!("got {} characters", text.len()),
            });
        }
        let mut bytes = [0u8; RUN_KEY_LEN];
        for (i, byte) in bytes.iter_mut().enumerate() {
            let pair = &text[2 * i..2 * i + 2];
            *byte = u8::from_str_radix(pair, 16).map_err(|_| RunKeyError {
                reason: format!("{pair:?} at position {} is not hexadecimal", 2 * i + 1),
            })?;
        }
        Ok(RunKey(bytes))
    }

    /// The key as lowercase hexadecimal digits.
    pub fn to_hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }

    fn tag(&self, key_expr: &str, signed: &[u8]) -> [u8; TAG_LEN] {
        let mut mac = blake3::Hasher::new_keyed(&self.0);
        mac.update(&(key_expr.len() as u64).to_le_bytes());
        mac.update(key_expr.as_bytes());
        mac.update(signed);
        *mac.finalize().as_bytes()
    }
}

/// An envelope that does not open.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum EnvelopeError {
    /// Too short, or not starting with [`MAGIC`]: not a message of this protocol.
    #[error("not a dptco message ({len} bytes)")]
    NotOurs {
        /// Length of what arrived.
        len: usize,
    },
    /// The sender speaks another version of the wire.
    #[error("the sender speaks wire version {theirs}; this build speaks version {ours}")]
    Version {
        /// The sender's version.
        theirs: u16,
        /// [`WIRE_VERSION`].
        ours: u16,
    },
    /// The tag does not match: the sender does not hold the run key, or the message was
    /// altered or published on another key expression.
    #[error("the message is not authenticated by the run key (a foreign or altered sample)")]
    Unauthenticated,
    /// Authenticated, but the body does not decode (postcard's error, quoted in the
    /// message).
    #[error("the message body does not decode: {cause}")]
    Body {
        /// The decoder's error.
        cause: postcard::Error,
    },
    /// Authenticated and decoded, but bytes follow the message.
    #[error("the message body does not decode: {bytes} bytes after the message")]
    Trailing {
        /// How many bytes follow.
        bytes: usize,
    },
}

/// Encodes `message` for `key_expr` under `key`, with version `version` (the current one is
/// [`WIRE_VERSION`]; others only to test refusals).
pub fn seal_version(key: &RunKey, key_expr: &str, message: &NetMessage, version: u16) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(64);
    bytes.extend_from_slice(&MAGIC);
    bytes.extend_from_slice(&version.to_le_bytes());
    // Serialising plain data into a vector cannot fail.
    let body = postcard::to_stdvec(message).expect("postcard encodes every NetMessage");
    bytes.extend_from_slice(&body);
    let tag = key.tag(key_expr, &bytes);
    bytes.extend_from_slice(&tag);
    bytes
}

/// Encodes `message` for `key_expr` under `key` at [`WIRE_VERSION`].
pub fn seal(key: &RunKey, key_expr: &str, message: &NetMessage) -> Vec<u8> {
    seal_version(key, key_expr, message, WIRE_VERSION)
}

/// Checks and decodes an envelope received on `key_expr`: the magic, then the version, then
/// the tag, then the body.
pub fn open(key: &RunKey, key_expr: &str, bytes: &[u8]) -> Result<NetMessage, EnvelopeError> {
    if bytes.len() < HEADER_LEN + TAG_LEN || bytes[..MAGIC.len()] != MAGIC {
        return Err(EnvelopeError::NotOurs { len: bytes.len() });
    }
    let version = u16::from_le_bytes([bytes[4], bytes[5]]);
    if version != WIRE_VERSION {
        return Err(EnvelopeError::Version {
            theirs: version,
            ours: WIRE_VERSION,
        });
    }
    let (signed, tag) = bytes.split_at(bytes.len() - TAG_LEN);
    let expected = key.tag(key_expr, signed);
    // Constant-time comparison of the tags.
    if blake3::Hash::from(expected) != blake3::Hash::from_bytes(tag.try_into().expect("32 bytes")) {
        return Err(EnvelopeError::Unauthenticated);
    }
    let (message, rest) = postcard::take_from_bytes::<NetMessage>(&signed[HEADER_LEN..])
        .map_err(|cause| EnvelopeError::Body { cause })?;
    if !rest.is_empty() {
        return Err(EnvelopeError::Trailing { bytes: rest.len() });
    }
    Ok(message)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::message::{DoneKind, TickKind};

    fn key(byte: u8) -> RunKey {
        RunKey::from_bytes([byte; RUN_KEY_LEN])
    }

    fn messages() -> Vec<NetMessage> {
        vec![
            NetMessage::Tick(WireTick {
                kind: TickKind::Run as u32,
                stage: 2,
                k: 41,
                t: 0.1 + 0.2,
                t_next: f64::MIN_POSITIVE,
                s: -0.0,
                h: 1e-300,
                mu: 1.0 / 3.0,
            }),
            NetMessage::Done(Done {
                k: u64::MAX,
                stage: 3,
                agent: 5,
                status: Done::STATUS_OK,
                kind: DoneKind::Ready as u32,
                error_norm: 0.1 + 0.7,
            }),
            NetMessage::Estimate {
                header: EstimateHeader {
                    k: 7,
                    stage: 1,
                    agent: 2,
                },
                varpi: vec![std::f64::consts::PI, -1e-310, 5e-324, f64::MAX],
            },
            NetMessage::Key(PublicKey {
                agent: 4,
                key: [9; 32],
            }),
        ]
    }

    #[test]
    fn every_message_crosses_bit_for_bit() {
        for m in messages() {
            let bytes = seal(&key(1), "dptco/r/varpi/2", &m);
            let back = open(&key(1), "dptco/r/varpi/2", &bytes).unwrap();
            assert_eq!(back, m);
            if let (NetMessage::Estimate { varpi: a, .. }, NetMessage::Estimate { varpi: b, .. }) =
                (&m, &back)
            {
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(a), bits(b));
            }
        }
    }

    #[test]
    fn another_key_another_key_expression_or_a_flipped_bit_is_refused() {
        let m = &messages()[2];
        let bytes = seal(&key(1), "dptco/r/varpi/2", m);
        assert_eq!(
            open(&key(2), "dptco/r/varpi/2", &bytes),
            Err(EnvelopeError::Unauthenticated)
        );
        assert_eq!(
            open(&key(1), "dptco/r/varpi/3", &bytes),
            Err(EnvelopeError::Unauthenticated)
        );
        for i in HEADER_LEN..bytes.len() {
            let mut flipped = bytes.clone();
            flipped[i] ^= 0x10;
            assert_eq!(
                open(&key(1), "dptco/r/varpi/2", &flipped),
                Err(EnvelopeError::Unauthenticated),
                "byte {i}"
            );
        }
    }

    #[test]
    fn another_version_is_named_before_anything_else() {
        let bytes = seal_version(&key(1), "k", &messages()[0], WIRE_VERSION + 1);
        assert_eq!(
            open(&key(3), "k", &bytes),
            Err(EnvelopeError::Version {
                theirs: WIRE_VERSION + 1,
                ours: WIRE_VERSION
            })
        );
        let text = open(&key(1), "k", &bytes).unwrap_err().to_string();
        assert!(
            text.contains(&format!("version {}", WIRE_VERSION + 1)),
            "{text}"
        );
    }

    #[test]
    fn foreign_bytes_are_not_ours() {
        assert_eq!(
            open(&key(1), "k", b"hello"),
            Err(EnvelopeError::NotOurs { len: 5 })
        );
        let mut bytes = seal(&key(1), "k", &messages()[1]);
        bytes[0] = b'X';
        assert!(matches!(
            open(&key(1), "k", &bytes),
            Err(EnvelopeError::NotOurs { .. })
        ));
    }

    #[test]
    fn run_keys_read_back_from_hex_and_bad_ones_are_named() {
        let k = RunKey::from_bytes(std::array::from_fn(|i| (i * 7) as u8));
        assert_eq!(RunKey::from_hex(&format!(" {}\n", k.to_hex())), Ok(k));
        let short = RunKey::from_hex("abcd").unwrap_err().to_string();
        assert!(short.contains("got 4 characters"), "{short}");
        let bad = RunKey::from_hex(&format!("zz{}", "0".repeat(62))).unwrap_err();
        assert!(bad.to_string().contains("\"zz\" at position 1"), "{bad}");
        assert_eq!(format!("{:?}", RunKey::from_bytes([1; 32])), "RunKey(..)");
    }
}
