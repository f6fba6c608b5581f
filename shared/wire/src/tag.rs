//! Round tags: which round of a run a message belongs to, and which round follows.
//!
//! A run is a sequence of rounds, one per Runge-Kutta stage of each tick: `(0, 0), (0, 1), ..,
//! (0, S - 1), (1, 0), ..`. Tags order lexicographically, so "later round" is `>`. An estimate
//! an agent publishes during round `r` is tagged [`Tag::next`] of `r`: its neighbours read it
//! in that next round.

use std::fmt;

/// The round `(k, stage)`: stage `stage` of tick `k`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct Tag {
    /// Tick number.
    pub k: u64,
    /// Stage within the tick, `0..stages`.
    pub stage: u32,
}

impl Tag {
    /// The first round of a run, `(0, 0)`: the initial estimates carry this tag.
    pub const START: Tag = Tag { k: 0, stage: 0 };

    /// The tag `(k, stage)`.
    pub fn new(k: u64, stage: u32) -> Self {
        Tag { k, stage }
    }

    /// The round after this one in a scheme of `stages` stages per tick.
    pub fn next(self, stages: u32) -> Tag {
        if self.stage + 1 < stages {
            Tag::new(self.k, self.stage + 1)
        } else {
            Tag::new(self.k + 1, 0)
        }
    }

    /// Whether this is the last round of its tick (the tick completes with it).
    pub fn ends_tick(self, stages: u32) -> bool {
        self.stage + 1 >= stages
    }
}

impl fmt::Display for Tag {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "(k={}, stage={})", self.k, self.stage)
    }
}

impl From<(u64, u32)> for Tag {
    fn from((k, stage): (u64, u32)) -> Self {
        Tag::new(k, stage)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn next_walks_the_stages_then_the_ticks() {
        let mut tag = Tag::START;
        let mut seen = vec![tag];
        for _ in 0..8 {
            tag = tag.next(4);
            seen.push(tag);
        }
        let expected: Vec<Tag> = [
            (0, 0),
            (0, 1),
            (0, 2),
            (0, 3),
            (1, 0),
            (1, 1),
            (1, 2),
            (1, 3),
            (2, 0),
        ]
        .into_iter()
        .map(Tag::from)
        .collect();
        assert_eq!(seen, expected);
        assert!(seen.windows(2).all(|w| w[0] < w[1]), "tags must increase");
    }

    #[test]
    fn a_one_stage_scheme_moves_a_tick_per_round() {
        assert_eq!(Tag::new(7, 0).next(1), Tag::new(8, 0));
        assert!(Tag::new(7, 0).ends_tick(1));
        assert!(!Tag::new(7, 0).ends_tick(2));
        assert!(Tag::new(7, 1).ends_tick(2));
    }

    #[test]
    fn order_is_tick_first() {
        assert!(Tag::new(1, 0) > Tag::new(0, 3));
        assert!(Tag::new(1, 2) > Tag::new(1, 1));
        assert_eq!(Tag::new(3, 1).to_string(), "(k=3, stage=1)");
    }
}
