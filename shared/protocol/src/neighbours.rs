//! The neighbour buffer: matches one neighbour's estimates to the round that needs them.
//!
//! A transport hands samples over in arrival order; a fast neighbour may already have
//! published the estimate of a later round when the reader asks for the current one, and a
//! stale sample may still sit in a queue. [`NeighbourBuffer`] keeps the later ones aside
//! (at most `capacity`, oldest dropped first), drops the older ones and copies out the one
//! whose tag is exactly the round asked for. It knows no transport: a transport calls
//! [`NeighbourBuffer::take_kept`] first and then feeds it received samples with
//! [`NeighbourBuffer::offer`] until one matches.

use dptco_wire::tag::Tag;
use std::cmp::Ordering;

/// A message a round needs from a neighbour that is not there: the same for every transport.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Missing {
    /// The neighbour's estimate for the round.
    #[error(
        "no estimate of neighbour agent {neighbour} tagged {tag}; latest seen: {:?}",
        .latest.map(|t| (t.k, t.stage))
    )]
    Estimate {
        /// Index of the neighbour.
        neighbour: usize,
        /// The requested round.
        tag: Tag,
        /// Tag of the latest sample received from this neighbour, if any.
        latest: Option<Tag>,
    },
    /// The neighbour's public key (masked mode), needed at the first tick.
    #[error("no public key of neighbour agent {neighbour} before the first tick")]
    Key {
        /// Index of the neighbour.
        neighbour: usize,
    },
}

/// What [`NeighbourBuffer::offer`] did with a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Offered {
    /// The sample is the one asked for; its values are in the output.
    Matched,
    /// The sample belongs to a later round and was kept for it.
    Kept,
    /// The sample belongs to an earlier round and was dropped.
    Dropped,
}

/// One neighbour's estimates received ahead of the round that needs them.
#[derive(Debug, Clone)]
pub struct NeighbourBuffer {
    neighbour: usize,
    capacity: usize,
    /// Estimates received ahead of the round that needs them, oldest first.
    ahead: Vec<(Tag, Vec<f64>)>,
    /// Tag of the latest estimate received.
    latest: Option<Tag>,
    /// Tag of the estimate last copied out.
    delivered: Option<Tag>,
}

impl NeighbourBuffer {
    /// A buffer for the estimates of agent index `neighbour`, keeping at most `capacity`
    /// estimates of later rounds.
    pub fn new(neighbour: usize, capacity: usize) -> Self {
        NeighbourBuffer {
            neighbour,
            capacity: capacity.max(1),
            ahead: Vec::new(),
            latest: None,
            delivered: None,
        }
    }

    /// The neighbour's agent index.
    pub fn neighbour(&self) -> usize {
        self.neighbour
    }

    /// Tag of the latest estimate received, if any (for error messages).
    pub fn latest(&self) -> Option<Tag> {
        self.latest
    }

    /// The error for a round `want` whose estimate from this neighbour is not there.
    pub fn missing(&self, want: Tag) -> Missing {
        Missing::Estimate {
            neighbour: self.neighbour,
            tag: want,
            latest: self.latest,
        }
    }

    /// Drops every kept estimate older than `want`; if one tagged `want` was kept, moves its
    /// values into `out` and returns `true`. If the estimate tagged `want` was already copied
    /// out, returns `true` and leaves `out` as it is: a wait that ran out of time with some
    /// neighbours' estimates in and tries again passes the same `out`, which holds them.
    pub fn take_kept(&mut self, want: Tag, out: &mut Vec<f64>) -> bool {
        if self.delivered == Some(want) {
            return true;
        }
        self.ahead.retain(|(tag, _)| *tag >= want);
        match self.ahead.iter().position(|(tag, _)| *tag == want) {
            Some(pos) => {
                let (_, values) = self.ahead.remove(pos);
                *out = values;
                self.delivered = Some(want);
                true
            }
            None => false,
        }
    }

    /// A received sample tagged `tag`: copied into `out` if it is `want`, kept if later,
    /// dropped if earlier.
    pub fn offer(&mut self, tag: Tag, values: &[f64], want: Tag, out: &mut Vec<f64>) -> Offered {
        self.latest = Some(tag);
        match tag.cmp(&want) {
            Ordering::Equal => {
                out.clear();
                out.extend_from_slice(values);
                self.delivered = Some(want);
                Offered::Matched
            }
            Ordering::Greater => {
                if self.ahead.len() >= self.capacity {
                    self.ahead.remove(0);
                }
                self.ahead.push((tag, values.to_vec()));
                Offered::Kept
            }
            Ordering::Less => Offered::Dropped,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(k: u64, stage: u32) -> Tag {
        Tag::new(k, stage)
    }

    #[test]
    fn a_second_request_for_the_tag_delivered_is_answered_from_the_callers_copy() {
        let mut buf = NeighbourBuffer::new(3, 4);
        let mut out = vec![];
        assert_eq!(
            buf.offer(t(0, 1), &[1.0], t(0, 1), &mut out),
            Offered::Matched
        );
        assert!(buf.take_kept(t(0, 1), &mut out));
        assert_eq!(out, vec![1.0]);
        assert!(!buf.take_kept(t(0, 2), &mut out));
    }

    #[test]
    fn the_exact_tag_is_copied_out() {
        let mut buf = NeighbourBuffer::new(3, 4);
        let mut out = vec![];
        assert!(!buf.take_kept(t(0, 1), &mut out));
        assert_eq!(
            buf.offer(t(0, 1), &[1.0, 2.0], t(0, 1), &mut out),
            Offered::Matched
        );
        assert_eq!(out, vec![1.0, 2.0]);
        assert_eq!(buf.latest(), Some(t(0, 1)));
        assert_eq!(buf.neighbour(), 3);
    }

    #[test]
    fn a_later_sample_waits_for_its_round_and_an_older_one_is_dropped() {
        let mut buf = NeighbourBuffer::new(0, 4);
        let mut out = vec![];
        assert_eq!(
            buf.offer(t(0, 0), &[9.0], t(0, 1), &mut out),
            Offered::Dropped
        );
        assert_eq!(buf.offer(t(0, 2), &[2.0], t(0, 1), &mut out), Offered::Kept);
        assert!(out.is_empty(), "nothing matched yet");
        assert!(!buf.take_kept(t(0, 1), &mut out), "(0, 2) is not (0, 1)");
        assert!(buf.take_kept(t(0, 2), &mut out));
        assert_eq!(out, vec![2.0]);
        out.clear();
        assert!(
            buf.take_kept(t(0, 2), &mut out),
            "asked again, the tag delivered is answered from the caller's copy"
        );
        assert!(out.is_empty(), "a kept sample is moved out once");
    }

    #[test]
    fn asking_for_a_later_round_forgets_the_earlier_kept_ones() {
        let mut buf = NeighbourBuffer::new(0, 4);
        let mut out = vec![];
        buf.offer(t(1, 0), &[1.0], t(0, 0), &mut out);
        buf.offer(t(1, 1), &[2.0], t(0, 0), &mut out);
        assert!(!buf.take_kept(t(1, 2), &mut out));
        assert!(
            !buf.take_kept(t(1, 1), &mut out),
            "(1, 1) was dropped by the later request"
        );
    }

    #[test]
    fn the_capacity_drops_the_oldest_kept_sample() {
        let mut buf = NeighbourBuffer::new(0, 2);
        let mut out = vec![];
        for stage in 1..=3 {
            assert_eq!(
                buf.offer(t(0, stage), &[stage as f64], t(0, 0), &mut out),
                Offered::Kept
            );
        }
        assert!(
            !buf.take_kept(t(0, 1), &mut out),
            "the oldest went when the third arrived"
        );
        assert!(buf.take_kept(t(0, 2), &mut out));
        assert_eq!(out, vec![2.0]);
        assert!(buf.take_kept(t(0, 3), &mut out));
        assert_eq!(out, vec![3.0]);
    }
}
