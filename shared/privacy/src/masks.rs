//! The masked privacy mode: pairwise zero-sum masks of the generator's initial multiplier.
//!
//! In the plain mode every agent starts its generator at `p_i(t0) = 0`. An observer that reads
//! `varpi_i` and every neighbour of `i` can then integrate `p_i` itself and solve the generator
//! for `grad f_i` (see `PRIVACY.md` and [`crate::attack`]). The masked mode hides `p_i(t0)`:
//!
//! 1. At start-up every agent draws an X25519 secret key from the operating system's random
//!    source and publishes its public key once, on its own key service (see the transport).
//! 2. Agents `i` and `j` on an edge compute the same X25519 shared secret; BLAKE3 in key
//!    derivation mode turns it into a 32-byte key, and BLAKE3's keyed mode (a PRF) expands that
//!    key into the pairwise mask `m_ij`, an `m`-vector with entries in `[-scale, scale]`
//!    ([`pairwise_mask`]). The mask is symmetric: `m_ij = m_ji`.
//! 3. Agent `i` starts at `p_i(t0) = p0_i + sum_j s_ij m_ij` over its neighbours, with
//!    `s_ij = +1` if `id_i < id_j` and `-1` otherwise ([`agent_mask`]). Each edge contributes
//!    `+m_ij` to one end and `-m_ij` to the other, so `sum_i p_i(t0)` is unchanged (zero up to
//!    rounding) and by Proposition prop:sol the optimum is unchanged.
//!
//! Only the two ends of an edge can compute its shared secret: an observer of every service sees
//! the public keys, never a secret key. The mask scale is public (`[privacy] mask_scale`).

use thiserror::Error;
use x25519_dalek::{PublicKey as DalekPublic, StaticSecret};

/// Length of an X25519 public key, secret key and shared secret in bytes.
pub const KEY_LEN: usize = 32;

/// BLAKE3 key-derivation context of the pairwise mask key.
const MASK_CONTEXT: &str =
    "dptco masked mode: pairwise mask of the initial generator multiplier p_i(t0), v1";

/// Failures of the key exchange.
#[derive(Debug, Error)]
pub enum PrivacyError {
    /// The operating system's random source failed (the cause is quoted in the message).
    #[error("cannot draw a secret key from the operating system's random source: {0}")]
    Randomness(getrandom::Error),
    /// A neighbour's public key gives a non-contributory shared secret (a low-order point).
    #[error("the public key of agent {neighbour} is not acceptable (low-order point)")]
    WeakKey {
        /// The neighbour's id.
        neighbour: u32,
    },
    /// An agent lists itself or another agent twice.
    #[error("agent {agent}: neighbour {neighbour} is itself or listed twice")]
    BadNeighbour {
        /// The agent's id.
        agent: u32,
        /// The offending neighbour id.
        neighbour: u32,
    },
}

/// One agent's X25519 key pair. The secret key never leaves the agent; it is wiped on drop.
pub struct KeyPair {
    secret: StaticSecret,
    public: DalekPublic,
}

impl std::fmt::Debug for KeyPair {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("KeyPair")
            .field("public", self.public.as_bytes())
            .finish_non_exhaustive()
    }
}

impl KeyPair {
    /// A fresh key pair from the operating system's random source.
    pub fn generate() -> Result<KeyPair, PrivacyError> {
        let mut bytes = [0u8; KEY_LEN];
        getrandom::fill(&mut bytes).map_err(PrivacyError::Randomness)?;
        let pair = KeyPair::from_secret_bytes(bytes);
        bytes.fill(0);
        Ok(pair)
    }

    /// The secret key's bytes, for the agent's own checkpoint (a file only it reads): a
    /// resumed agent rebuilds the same pair with [`Self::from_secret_bytes`], so the masks of
    /// a resumed run are those of the first start.
    pub fn secret_bytes(&self) -> [u8; KEY_LEN] {
        self.secret.to_bytes()
    }

    /// The key pair of a given secret key (tests, reproducible experiments, and an agent
    /// resumed from its checkpoint).
    pub fn from_secret_bytes(bytes: [u8; KEY_LEN]) -> KeyPair {
        let secret = StaticSecret::from(bytes);
        let public = DalekPublic::from(&secret);
        KeyPair { secret, public }
    }

    /// The public key, as published on the agent's key service.
    pub fn public_key(&self) -> [u8; KEY_LEN] {
        self.public.to_bytes()
    }

    /// The pairwise mask of the edge between this agent (`own_id`) and the agent `their_id`
    /// whose public key is `their_public`. Both ends obtain the same vector.
    pub fn pairwise_mask(
        &self,
        own_id: u32,
        their_id: u32,
        their_public: &[u8; KEY_LEN],
        dim: usize,
        scale: f64,
    ) -> Result<Vec<f64>, PrivacyError> {
        let shared = self
            .secret
            .diffie_hellman(&DalekPublic::from(*their_public));
        if !shared.was_contributory() {
            return Err(PrivacyError::WeakKey {
                neighbour: their_id,
            });
        }
        Ok(pairwise_mask(
            shared.as_bytes(),
            own_id,
            their_id,
            dim,
            scale,
        ))
    }
}

/// The pairwise mask of the edge `{id_a, id_b}` from the edge's shared secret: `dim` entries in
/// `[-scale, scale)`, the same for both orders of the ids.
///
/// The key is `BLAKE3-derive-key(context, shared_secret)`; the entries are read from the keyed
/// BLAKE3 output stream over `(min id, max id, dim)`, 8 bytes each, the top 53 bits mapped to
/// `[0, 1)` and then affinely to `[-scale, scale)`.
pub fn pairwise_mask(
    shared_secret: &[u8; KEY_LEN],
    id_a: u32,
    id_b: u32,
    dim: usize,
    scale: f64,
) -> Vec<f64> {
    let key = blake3::derive_key(MASK_CONTEXT, shared_secret);
    let (lo, hi) = (id_a.min(id_b), id_a.max(id_b));
    let mut hasher = blake3::Hasher::new_keyed(&key);
    hasher.update(&lo.to_le_bytes());
    hasher.update(&hi.to_le_bytes());
    hasher.update(&(dim as u64).to_le_bytes());
    let mut stream = hasher.finalize_xof();
    let mut out = Vec::with_capacity(dim);
    let mut word = [0u8; 8];
    for _ in 0..dim {
        stream.fill(&mut word);
        let unit = (u64::from_le_bytes(word) >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
        out.push(scale * (2.0 * unit - 1.0));
    }
    out
}

/// The sign with which agent `own_id` adds the mask of its edge to `their_id`.
pub fn mask_sign(own_id: u32, their_id: u32) -> f64 {
    if own_id < their_id {
        1.0
    } else {
        -1.0
    }
}

/// Agent `own_id`'s total mask `sum_j s_ij m_ij` over its neighbours, given as
/// `(id, public key)` in the agent's neighbour order.
pub fn agent_mask(
    keys: &KeyPair,
    own_id: u32,
    neighbours: &[(u32, [u8; KEY_LEN])],
    dim: usize,
    scale: f64,
) -> Result<Vec<f64>, PrivacyError> {
    let mut total = vec![0.0; dim];
    for (n, (id, public)) in neighbours.iter().enumerate() {
        if *id == own_id || neighbours[..n].iter().any(|(other, _)| other == id) {
            return Err(PrivacyError::BadNeighbour {
                agent: own_id,
                neighbour: *id,
            });
        }
        let sign = mask_sign(own_id, *id);
        let mask = keys.pairwise_mask(own_id, *id, public, dim, scale)?;
        for (t, m) in total.iter_mut().zip(&mask) {
            *t += sign * m;
        }
    }
    Ok(total)
}

/// Every agent's total mask of a network whose key pairs are all known (the in-process
/// simulator, tests): `keys[i]` belongs to agent `ids[i]`, `neighbours[i]` lists agent `i`'s
/// neighbours by index. Uses [`agent_mask`] per agent, exactly as the agents do.
pub fn network_masks(
    ids: &[u32],
    neighbours: &[Vec<usize>],
    keys: &[KeyPair],
    dim: usize,
    scale: f64,
) -> Result<Vec<Vec<f64>>, PrivacyError> {
    (0..ids.len())
        .map(|i| {
            let theirs: Vec<(u32, [u8; KEY_LEN])> = neighbours[i]
                .iter()
                .map(|&j| (ids[j], keys[j].public_key()))
                .collect();
            agent_mask(&keys[i], ids[i], &theirs, dim, scale)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pair(seed: u8) -> KeyPair {
        let mut bytes = [0u8; KEY_LEN];
        for (i, b) in bytes.iter_mut().enumerate() {
            *b = seed.wrapping_mul(31).wrapping_add(i as u8);
        }
        KeyPair::from_secret_bytes(bytes)
    }

    fn ring(n: usize) -> Vec<Vec<usize>> {
        (0..n).map(|i| vec![(i + n - 1) % n, (i + 1) % n]).collect()
    }

    #[test]
    fn both_ends_of_an_edge_derive_the_same_mask_within_the_scale() {
        let (a, b) = (pair(1), pair(2));
        let ab = a.pairwise_mask(3, 8, &b.public_key(), 5, 7.5).unwrap();
        let ba = b.pairwise_mask(8, 3, &a.public_key(), 5, 7.5).unwrap();
        assert_eq!(ab, ba);
        assert_eq!(ab.len(), 5);
        assert!(ab.iter().all(|x| x.abs() <= 7.5));
        // Another edge, another agent pair or another dimension gives another mask.
        let c = pair(3);
        let ac = a.pairwise_mask(3, 9, &c.public_key(), 5, 7.5).unwrap();
        assert!(ab.iter().zip(&ac).all(|(x, y)| x != y));
        let ab_ids = a.pairwise_mask(3, 9, &b.public_key(), 5, 7.5).unwrap();
        assert!(ab.iter().zip(&ab_ids).all(|(x, y)| x != y));
        assert_eq!(mask_sign(3, 8), 1.0);
        assert_eq!(mask_sign(8, 3), -1.0);
    }

    #[test]
    fn masks_sum_to_zero_over_the_network_and_are_of_the_scale() {
        for n in [2usize, 3, 6, 24] {
            let ids: Vec<u32> = (0..n as u32).map(|i| 100 - 3 * i).collect();
            let keys: Vec<KeyPair> = (0..n).map(|i| pair(i as u8 + 10)).collect();
            let neighbours = if n == 2 {
                vec![vec![1], vec![0]]
            } else {
                ring(n)
            };
            let scale = 50.0;
            let masks = network_masks(&ids, &neighbours, &keys, 3, scale).unwrap();
            for c in 0..3 {
                let sum: f64 = masks.iter().map(|m| m[c]).sum();
                assert!(sum.abs() <= 1e-13 * scale, "n = {n}: sum {sum:e}");
                let largest = masks.iter().map(|m| m[c].abs()).fold(0.0, f64::max);
                assert!(largest > 0.1 * scale, "n = {n}: masks of size {largest}");
            }
        }
    }

    #[test]
    fn fresh_keys_differ_and_bad_neighbours_are_refused() {
        let (a, b) = (KeyPair::generate().unwrap(), KeyPair::generate().unwrap());
        assert_ne!(a.public_key(), b.public_key());
        // The all-zero point has low order: no contributory secret.
        assert!(matches!(
            a.pairwise_mask(1, 2, &[0u8; KEY_LEN], 2, 1.0),
            Err(PrivacyError::WeakKey { neighbour: 2 })
        ));
        let pk = b.public_key();
        assert!(matches!(
            agent_mask(&a, 1, &[(2, pk), (2, pk)], 2, 1.0),
            Err(PrivacyError::BadNeighbour { .. })
        ));
        assert!(matches!(
            agent_mask(&a, 1, &[(1, pk)], 2, 1.0),
            Err(PrivacyError::BadNeighbour { .. })
        ));
    }
}
