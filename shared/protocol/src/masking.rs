//! The masked privacy mode's material of one agent, built in one place for the agent process
//! and the simulator alike.

use crate::transport::KEY_LEN;
use dptco_formats::scenario::Scenario;
use dptco_privacy::masks::{self, KeyPair, PrivacyError};

/// One agent's key pair (drawn by the caller) and what its mask depends on.
pub struct Masking {
    /// This agent's X25519 key pair.
    pub keys: KeyPair,
    /// The neighbours' ids, in the order of the run's neighbour list.
    pub neighbour_ids: Vec<u32>,
    /// Entries of a pairwise mask lie in `[-scale, scale]`.
    pub scale: f64,
}

impl Masking {
    /// The masking of agent `index` of `scenario` with key pair `keys`: its neighbours in the
    /// topology's order (the run's neighbour list, [`crate::transport::RunConfig::from_topology`])
    /// and the scenario's mask scale.
    pub fn for_agent(scenario: &Scenario, index: usize, keys: KeyPair) -> Masking {
        let topology = &scenario.topology;
        Masking {
            keys,
            neighbour_ids: topology
                .neighbours(index)
                .iter()
                .map(|&(j, _)| topology.id_of(j).unwrap_or(u32::MAX))
                .collect(),
            scale: scenario.spec.privacy.mask_scale,
        }
    }

    /// The mask of agent `own_id`'s `p_i(t0)` in dimension `dim`, from its neighbours' public
    /// keys `theirs` (in the order of [`Self::neighbour_ids`]).
    pub fn mask(
        &self,
        own_id: u32,
        theirs: Vec<[u8; KEY_LEN]>,
        dim: usize,
    ) -> Result<Vec<f64>, PrivacyError> {
        let neighbours: Vec<(u32, [u8; KEY_LEN])> =
            self.neighbour_ids.iter().copied().zip(theirs).collect();
        masks::agent_mask(&self.keys, own_id, &neighbours, dim, self.scale)
    }
}
