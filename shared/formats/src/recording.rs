//! Recordings of every wire sample of a run, in a compact `postcard` encoding.
//!
//! A recording file is a sequence of COBS-framed `postcard` records, each ended by a zero
//! byte: first a [`Header`], then one [`WireMessage`] per sample in the order the recorder
//! received it: the wire's own types, as an observer of the run decodes them. Framing each record on its own means a recording cut short by a crash is
//! still readable up to its last whole record. A reader turns the estimates back into
//! per-agent `varpi` tables ([`Recording::varpi_tables`]).
//!
//! The records hold exactly what travels on the wire (clock ticks, done reports, estimates and,
//! in the masked privacy mode, public keys), nothing else: observers of a run's traffic read
//! these files (`dptco_privacy::attack`).

use dptco_wire::message::WireMessage;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use thiserror::Error;

/// Format version written in every header.
pub const VERSION: u32 = 4;

/// File name of a run's recording inside its output directory.
pub const FILE_NAME: &str = "recording.postcard";

/// First record of a file: what the samples belong to (public data only).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Format version ([`VERSION`]).
    pub version: u32,
    /// Run id.
    pub run: String,
    /// Problem dimension.
    pub dimension: u32,
    /// Agent ids by agent index (the index is what the wire carries).
    pub agent_ids: Vec<u32>,
}

/// Problems reading or writing a recording. Every message names the file; causes are quoted
/// in the message and deliberately not error `source`s, so that an error chain printed with
/// `{:#}` does not repeat them.
#[derive(Debug, Error)]
pub enum RecordingError {
    /// File system error.
    #[error("{path}: cannot {action}: {cause}")]
    Io {
        /// The file.
        path: String,
        /// What was being done: `read`, `create`, `write`, `flush`.
        action: &'static str,
        /// Cause.
        cause: std::io::Error,
    },
    /// A record cannot be encoded.
    #[error("{path}: record {index} cannot be encoded: {cause}")]
    Encode {
        /// The file.
        path: String,
        /// Record number (0 = header).
        index: usize,
        /// The encoder's error.
        cause: postcard::Error,
    },
    /// A record does not decode.
    #[error("{path}: record {index} does not decode: {cause}")]
    Decode {
        /// The file.
        path: String,
        /// Record number (0 = header).
        index: usize,
        /// The decoder's error.
        cause: postcard::Error,
    },
    /// The header is missing or of another version.
    #[error("{path}: {reason}")]
    BadHeader {
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
}

/// Writes a recording record by record.
pub struct RecordingWriter<W: Write> {
    out: W,
    /// Where the records go, quoted by the errors.
    path: String,
    /// Records written so far, the header included.
    count: usize,
}

impl RecordingWriter<BufWriter<File>> {
    /// Create (or truncate) the file `path` and start a recording in it with its header.
    pub fn create(path: &Path, header: &Header) -> Result<Self, RecordingError> {
        let file = File::create(path).map_err(|cause| RecordingError::Io {
            path: path.display().to_string(),
            action: "create",
            cause,
        })?;
        RecordingWriter::new(BufWriter::new(file), header, path)
    }
}

impl<W: Write> RecordingWriter<W> {
    /// Start a recording with its header in `out`; `path` names the destination in errors.
    pub fn new(out: W, header: &Header, path: &Path) -> Result<Self, RecordingError> {
        let mut writer = RecordingWriter {
            out,
            path: path.display().to_string(),
            count: 0,
        };
        writer.put(header)?;
        Ok(writer)
    }

    /// Append one record.
    pub fn write(&mut self, record: &WireMessage) -> Result<(), RecordingError> {
        self.put(record)
    }

    /// Flush buffered records.
    pub fn flush(&mut self) -> Result<(), RecordingError> {
        self.out
            .flush()
            .map_err(|cause| self.io_error("flush", cause))
    }

    fn put<T: Serialize>(&mut self, value: &T) -> Result<(), RecordingError> {
        let bytes = postcard::to_stdvec_cobs(value).map_err(|cause| RecordingError::Encode {
            path: self.path.clone(),
            index: self.count,
            cause,
        })?;
        self.out
            .write_all(&bytes)
            .map_err(|cause| self.io_error("write", cause))?;
        self.count += 1;
        Ok(())
    }

    fn io_error(&self, action: &'static str, cause: std::io::Error) -> RecordingError {
        RecordingError::Io {
            path: self.path.clone(),
            action,
            cause,
        }
    }
}

/// A recording read back.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// The header.
    pub header: Header,
    /// Every record after the header, in file order.
    pub records: Vec<WireMessage>,
}

/// One row of a `varpi` table: the round tag and the value.
pub type TaggedVarpi = (u64, u32, Vec<f64>);

impl Recording {
    /// Read a recording file; a final partial record (cut by a crash) is ignored.
    pub fn read(path: &Path) -> Result<Recording, RecordingError> {
        let name = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|cause| RecordingError::Io {
            path: name.clone(),
            action: "read",
            cause,
        })?;
        let mut frames: Vec<Vec<u8>> = Vec::new();
        let mut current = Vec::new();
        for b in bytes {
            current.push(b);
            if b == 0 {
                frames.push(std::mem::take(&mut current));
            }
        }
        let mut frames = frames.into_iter();
        let mut first = frames.next().ok_or_else(|| RecordingError::BadHeader {
            path: name.clone(),
            reason: "empty file".into(),
        })?;
        let header: Header =
            postcard::from_bytes_cobs(&mut first).map_err(|cause| RecordingError::Decode {
                path: name.clone(),
                index: 0,
                cause,
            })?;
        if header.version != VERSION {
            return Err(RecordingError::BadHeader {
                path: name,
                reason: format!("version {} (this reader knows {VERSION})", header.version),
            });
        }
        let mut records = Vec::new();
        for (i, mut frame) in frames.enumerate() {
            let r: WireMessage =
                postcard::from_bytes_cobs(&mut frame).map_err(|cause| RecordingError::Decode {
                    path: name.clone(),
                    index: i + 1,
                    cause,
                })?;
            records.push(r);
        }
        Ok(Recording { header, records })
    }

    /// Every agent's estimates in the order they were published, keyed by agent id.
    pub fn varpi_tables(&self) -> BTreeMap<u32, Vec<TaggedVarpi>> {
        let mut out: BTreeMap<u32, Vec<TaggedVarpi>> = BTreeMap::new();
        for r in &self.records {
            if let WireMessage::Estimate { header, varpi } = r {
                out.entry(self.agent_id(header.agent)).or_default().push((
                    header.k,
                    header.stage,
                    varpi.clone(),
                ));
            }
        }
        for rows in out.values_mut() {
            rows.sort_by_key(|(k, stage, _)| (*k, *stage));
        }
        out
    }

    /// The id of the agent with topology index `index` (`u32::MAX` if the header has none).
    fn agent_id(&self, index: u32) -> u32 {
        self.header
            .agent_ids
            .get(index as usize)
            .copied()
            .unwrap_or(u32::MAX)
    }

    /// Every public key of the recording (masked mode), keyed by agent id, in file order.
    pub fn public_keys(&self) -> BTreeMap<u32, Vec<[u8; 32]>> {
        let mut out: BTreeMap<u32, Vec<[u8; 32]>> = BTreeMap::new();
        for r in &self.records {
            if let WireMessage::PublicKey(key) = r {
                out.entry(self.agent_id(key.agent))
                    .or_default()
                    .push(key.key);
            }
        }
        out
    }

    /// One agent's table as CSV text: `k, stage, varpi1..varpim`.
    pub fn varpi_csv(&self, id: u32) -> Option<String> {
        let tables = self.varpi_tables();
        let rows = tables.get(&id)?;
        let m = self.header.dimension as usize;
        let mut s = String::from("k,stage");
        for i in 1..=m {
            s.push_str(&format!(",varpi{i}"));
        }
        s.push('\n');
        for (k, stage, v) in rows {
            s.push_str(&format!("{k},{stage}"));
            for x in v {
                s.push_str(&format!(",{x:?}"));
            }
            s.push('\n');
        }
        Some(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dptco_engine::clock::Tick;
    use dptco_wire::message::{Done, EstimateHeader, PublicKey, WireTick};

    #[test]
    fn round_trip_and_truncation() {
        let header = Header {
            version: VERSION,
            run: "r1".into(),
            dimension: 2,
            agent_ids: vec![7, 9],
        };
        let mut w = RecordingWriter::new(Vec::new(), &header, Path::new("memory")).unwrap();
        let estimate = |agent, k, stage, varpi| WireMessage::Estimate {
            header: EstimateHeader { k, stage, agent },
            varpi,
        };
        let tick = Tick {
            k: 0,
            t: 0.0,
            t_next: 0.1,
            s: 0.0,
            h: 0.1,
            mu: 1.0,
        };
        let recs = vec![
            estimate(1, 0, 0, vec![1.0, -0.0]),
            WireMessage::Tick(WireTick::round(&tick, 0)),
            WireMessage::Done(Done {
                k: 0,
                stage: 0,
                agent: 1,
                status: 0,
                kind: 0,
                error_norm: 0.25,
            }),
            estimate(0, 0, 1, vec![f64::MIN_POSITIVE, 3.5]),
            WireMessage::PublicKey(PublicKey {
                agent: 1,
                key: [0xa5; 32],
            }),
        ];
        for r in &recs {
            w.write(r).unwrap();
        }
        let mut bytes = w.out;
        let dir = std::env::temp_dir().join(format!("dptco-rec-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(FILE_NAME);
        std::fs::write(&path, &bytes).unwrap();
        let back = Recording::read(&path).unwrap();
        assert_eq!(back.header, header);
        assert_eq!(back.records, recs);
        let tables = back.varpi_tables();
        assert_eq!(tables[&9], vec![(0, 0, vec![1.0, -0.0])]);
        assert_eq!(tables[&7], vec![(0, 1, vec![f64::MIN_POSITIVE, 3.5])]);
        assert_eq!(back.public_keys()[&9], vec![[0xa5; 32]]);
        // A crash mid-record leaves a readable prefix.
        bytes.truncate(bytes.len() - 3);
        std::fs::write(&path, &bytes).unwrap();
        assert_eq!(
            Recording::read(&path).unwrap().records.len(),
            recs.len() - 1
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A destination that refuses every byte.
    struct Full;

    impl Write for Full {
        fn write(&mut self, _: &[u8]) -> std::io::Result<usize> {
            Err(std::io::Error::from_raw_os_error(28))
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn errors_name_the_file() {
        let header = Header {
            version: VERSION,
            run: "r1".into(),
            dimension: 1,
            agent_ids: vec![1],
        };
        let path = Path::new("/dptco-no-such-dir/recording.postcard");
        let err = RecordingWriter::create(path, &header)
            .err()
            .expect("refused");
        assert!(
            err.to_string()
                .starts_with(&format!("{}: cannot create: ", path.display())),
            "{err}"
        );
        let err = RecordingWriter::new(Full, &header, path)
            .err()
            .expect("refused");
        assert!(
            err.to_string()
                .starts_with(&format!("{}: cannot write: ", path.display())),
            "{err}"
        );
        let err = Recording::read(path).unwrap_err();
        assert!(
            err.to_string()
                .starts_with(&format!("{}: cannot read: ", path.display())),
            "{err}"
        );
        // A header that does not decode keeps the decoder's error.
        let path = std::env::temp_dir().join(format!("dptco-recording-{}", std::process::id()));
        std::fs::write(&path, [0xff, 0xff, 0x00]).unwrap();
        let err = Recording::read(&path).unwrap_err();
        let message = err.to_string();
        assert!(
            matches!(err, RecordingError::Decode { index: 0, .. }),
            "{err:?}"
        );
        assert!(
            message.starts_with(&format!("{}: record 0 does not decode: ", path.display())),
            "{message}"
        );
        std::fs::remove_file(&path).unwrap();
    }
}
