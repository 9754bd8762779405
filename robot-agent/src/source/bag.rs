//! ROS 2 bags in MCAP: a rosbag2 folder (its `metadata.yaml` lists the files and names
//! the storage and compression) or one `.mcap` (or `.mcap.zstd`) file. Messages are
//! streamed file by file in the order they were written, with constant memory (mcap's
//! streaming reader). MCAP's zstd and lz4 chunks are decompressed, and so is rosbag2's
//! own zstd compression, of whole files (`compression_mode: FILE`) or of each message
//! (`MESSAGE`).

use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use serde::Serialize;
use sitetrack_common::Clock;
use sitetrack_perception::{Paired, PairingCounters};

use super::Source;
use crate::ros::{Intake, IntakeCounters, RosConfig};
use crate::runner::{Pace, pace};

/// Why a bag cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// The file or folder cannot be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the system said.
        source: std::io::Error,
    },
    /// `metadata.yaml` cannot be used.
    #[error("{}: {message}", path.display())]
    Metadata {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        message: String,
    },
    /// The bag is not MCAP.
    #[error("{}: storage {storage:?} is not supported; sitetrack reads MCAP bags (convert with `ros2 bag convert` or rosbags-convert)", path.display())]
    Storage {
        /// The bag.
        path: PathBuf,
        /// Its storage identifier.
        storage: String,
    },
    /// Neither a rosbag2 folder nor an MCAP file.
    #[error("{}: not a ROS 2 bag (a folder with metadata.yaml, or an .mcap file)", path.display())]
    NotABag {
        /// The path given.
        path: PathBuf,
    },
    /// The MCAP file is corrupt or truncated.
    #[error("{}: {source}", path.display())]
    Mcap {
        /// The file.
        path: PathBuf,
        /// What mcap said.
        source: mcap::McapError,
    },
    /// A message's rosbag2 zstd compression cannot be undone.
    #[error("{}: message {sequence} on {topic}: zstd: {source}", path.display())]
    Decompress {
        /// The file.
        path: PathBuf,
        /// The message's topic.
        topic: String,
        /// Its sequence number.
        sequence: u32,
        /// What zstd said.
        source: std::io::Error,
    },
}

#[derive(Debug, serde::Deserialize)]
struct Metadata {
    rosbag2_bagfile_information: BagInfo,
}

#[derive(Debug, serde::Deserialize)]
struct BagInfo {
    storage_identifier: String,
    #[serde(default)]
    relative_file_paths: Vec<String>,
    #[serde(default)]
    compression_format: String,
    #[serde(default)]
    compression_mode: String,
}

/// rosbag2's compression of a bag (on top of MCAP's own chunk compression).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Compression {
    /// No rosbag2 compression.
    None,
    /// Every file is one zstd stream.
    File,
    /// Every message's data is one zstd frame.
    Message,
}

/// One message of a bag.
#[derive(Debug, Clone)]
pub struct BagMessage {
    pub topic: String,
    /// Schema name, e.g. `sensor_msgs/msg/PointCloud2`, when the bag has one.
    pub schema: Option<String>,
    /// Message encoding; ROS 2 writes `cdr`.
    pub encoding: String,
    pub log_time_ns: u64,
    pub data: Vec<u8>,
}

/// An opened bag: its MCAP files in order.
#[derive(Debug, Clone)]
pub struct Bag {
    files: Vec<PathBuf>,
    compression: Compression,
    total_bytes: u64,
    read_bytes: Arc<AtomicU64>,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> BagError + '_ {
    move |source| BagError::Io { path: path.to_path_buf(), source }
}

impl Bag {
    /// Opens a rosbag2 folder, its `metadata.yaml`, or an `.mcap` / `.mcap.zstd` file.
    pub fn open(path: &Path) -> Result<Self, BagError> {
        let meta = std::fs::metadata(path).map_err(io(path))?;
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let (files, compression) = if meta.is_dir() {
            Self::folder_files(path, &path.join("metadata.yaml"))?
        } else if name == "metadata.yaml" {
            Self::folder_files(path.parent().unwrap_or(Path::new(".")), path)?
        } else if name.ends_with(".mcap") {
            (vec![path.to_path_buf()], Compression::None)
        } else if name.ends_with(".mcap.zstd") {
            (vec![path.to_path_buf()], Compression::File)
        } else if path.extension().is_some_and(|e| e == "db3") {
            return Err(BagError::Storage { path: path.to_path_buf(), storage: "sqlite3".into() });
        } else {
            return Err(BagError::NotABag { path: path.to_path_buf() });
        };
        let mut total_bytes = 0;
        for f in &files {
            total_bytes += std::fs::metadata(f).map_err(io(f))?.len();
        }
        Ok(Self { files, compression, total_bytes, read_bytes: Arc::new(AtomicU64::new(0)) })
    }

    fn folder_files(dir: &Path, metadata: &Path) -> Result<(Vec<PathBuf>, Compression), BagError> {
        if !metadata.exists() {
            return Err(BagError::NotABag { path: dir.to_path_buf() });
        }
        let text = std::fs::read_to_string(metadata).map_err(io(metadata))?;
        let m: Metadata =
            serde_yaml::from_str(&text).map_err(|e| BagError::Metadata { path: metadata.to_path_buf(), message: e.to_string() })?;
        let info = m.rosbag2_bagfile_information;
        if info.storage_identifier != "mcap" {
            return Err(BagError::Storage { path: dir.to_path_buf(), storage: info.storage_identifier });
        }
        let compression = match (info.compression_mode.to_ascii_uppercase().as_str(), info.compression_format.as_str()) {
            ("" | "NONE", _) => Compression::None,
            ("FILE", "zstd") => Compression::File,
            ("MESSAGE", "zstd") => Compression::Message,
            (mode, format) => {
                return Err(BagError::Metadata {
                    path: metadata.to_path_buf(),
                    message: format!("compression {mode} {format:?} is not supported (zstd is)"),
                });
            }
        };
        if info.relative_file_paths.is_empty() {
            return Err(BagError::Metadata { path: metadata.to_path_buf(), message: "relative_file_paths lists no file".into() });
        }
        let mut files = Vec::new();
        for rel in &info.relative_file_paths {
            // Older rosbag2 versions wrote the paths with the folder's name in front.
            let direct = dir.join(rel);
            let file = if direct.exists() { direct } else { dir.join(Path::new(rel).file_name().unwrap_or_default()) };
            if !file.exists() {
                return Err(BagError::Metadata { path: metadata.to_path_buf(), message: format!("{rel} is listed but missing") });
            }
            files.push(file);
        }
        Ok((files, compression))
    }

    /// Size of the bag's files, bytes.
    pub fn total_bytes(&self) -> u64 {
        self.total_bytes
    }

    /// Bytes read so far (for a progress bar).
    pub fn read_bytes(&self) -> u64 {
        self.read_bytes.load(Ordering::Relaxed)
    }

    /// Every message, file after file. An unreadable file or a corrupt record ends the
    /// iteration with its error; the messages before it have been yielded.
    pub fn messages(&self) -> impl Iterator<Item = Result<BagMessage, BagError>> + '_ {
        self.read_bytes.store(0, Ordering::Relaxed);
        let mut files = self.files.iter();
        let mut current: Option<(PathBuf, mcap::io::MessageReader<Box<dyn Read + Send>>)> = None;
        let compression = self.compression;
        let mut failed = false;
        std::iter::from_fn(move || {
            loop {
                if failed {
                    return None;
                }
                if current.is_none() {
                    let path = files.next()?;
                    let opened = File::open(path).and_then(|f| {
                        let counted = BufReader::with_capacity(1 << 20, Counting { inner: f, count: self.read_bytes.clone() });
                        Ok(match compression {
                            Compression::File => Box::new(zstd::stream::read::Decoder::with_buffer(counted)?) as Box<dyn Read + Send>,
                            _ => Box::new(counted) as Box<dyn Read + Send>,
                        })
                    });
                    match opened {
                        Ok(reader) => current = Some((path.clone(), mcap::io::MessageReader::new(reader))),
                        Err(e) => {
                            failed = true;
                            return Some(Err(BagError::Io { path: path.clone(), source: e }));
                        }
                    }
                }
                let (path, reader) = current.as_mut()?;
                match reader.next() {
                    Some(Ok(m)) => {
                        let data = if compression == Compression::Message {
                            match zstd::stream::decode_all(&m.data[..]) {
                                Ok(d) => d,
                                Err(source) => {
                                    failed = true;
                                    let (topic, sequence) = (m.channel.topic.clone(), m.sequence);
                                    return Some(Err(BagError::Decompress { path: path.clone(), topic, sequence, source }));
                                }
                            }
                        } else {
                            m.data.into_owned()
                        };
                        return Some(Ok(BagMessage {
                            topic: m.channel.topic.clone(),
                            schema: m.channel.schema.as_ref().map(|s| s.name.clone()),
                            encoding: m.channel.message_encoding.clone(),
                            log_time_ns: m.log_time,
                            data,
                        }));
                    }
                    Some(Err(e)) => {
                        failed = true;
                        return Some(Err(BagError::Mcap { path: path.clone(), source: e }));
                    }
                    None => current = None,
                }
            }
        })
    }
}

#[derive(Debug)]
struct Counting {
    inner: File,
    count: Arc<AtomicU64>,
}

impl Read for Counting {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.count.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }
}
/// Messages of a bag by what became of them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct MessageCounters {
    /// Messages read.
    pub messages: u64,
    /// Messages on topics the configuration does not name (skipped).
    pub other_topics: u64,
    /// Messages on our topics in another encoding than CDR.
    pub not_cdr: u64,
}

/// A bag's scans, paired, in stamp order; with a clock (`--realtime`), at the recorded
/// pace and restamped so that the first scan is now, as a live robot would send them.
pub struct BagSource<'b, C> {
    messages: Box<dyn Iterator<Item = Result<BagMessage, BagError>> + Send + 'b>,
    clock: Option<C>,
    /// Wall time and bag stamp of the first scan, when paced.
    first: Option<(i64, i64)>,
    intake: Intake,
    counters: MessageCounters,
    done: bool,
    error: Option<BagError>,
    /// A scan restamped and waiting for its time.
    pending: Option<Paired>,
    warned: u64,
}

impl<C> std::fmt::Debug for BagSource<'_, C> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BagSource")
            .field("intake", &self.intake)
            .field("counters", &self.counters)
            .field("done", &self.done)
            .finish_non_exhaustive()
    }
}

impl<'b, C: Clock> BagSource<'b, C> {
    /// The bag's scans paired as `config` says; paced on `clock` if one is given.
    pub fn new(bag: &'b Bag, config: &RosConfig, clock: Option<C>) -> Self {
        Self {
            messages: Box::new(bag.messages()),
            clock,
            first: None,
            intake: Intake::new(config),
            counters: MessageCounters::default(),
            done: false,
            error: None,
            pending: None,
            warned: 0,
        }
    }

    /// Runs `stage` on the image topic's messages, in line: the same boxes every replay.
    pub fn set_camera(&mut self, stage: Box<dyn crate::camera::ImageStage>) {
        self.intake.set_camera(stage);
    }

    /// The bag's messages by what became of them.
    pub fn messages(&self) -> &MessageCounters {
        &self.counters
    }

    /// Messages not taken, by topic and reason.
    pub fn intake(&self) -> &IntakeCounters {
        self.intake.counters()
    }

    /// What the pairing did.
    pub fn pairing(&self) -> &PairingCounters {
        self.intake.pairing()
    }

    /// The error that ended the bag early (a truncated or corrupt file), if any; the
    /// scans before it were all yielded.
    pub fn error(&self) -> Option<&BagError> {
        self.error.as_ref()
    }

    fn take(&mut self, m: BagMessage) {
        self.counters.messages += 1;
        let Some(topic) = self.intake.topic(&m.topic) else {
            self.counters.other_topics += 1;
            return;
        };
        if m.encoding != "cdr" {
            self.counters.not_cdr += 1;
            return;
        }
        if let Err(e) = self.intake.message(topic, m.schema.as_deref(), &m.data) {
            self.warned += 1;
            if self.warned <= 10 {
                tracing::warn!("message at log time {} ns skipped: {e}", m.log_time_ns);
            }
        }
    }

    /// The next paired scan in stamp order, unpaced.
    fn next_paired(&mut self) -> Option<Paired> {
        loop {
            if let Some(p) = self.intake.next(self.done) {
                return Some(p);
            }
            if self.done {
                return None;
            }
            match self.messages.next() {
                Some(Ok(m)) => self.take(m),
                Some(Err(e)) => {
                    self.error = Some(e);
                    self.done = true;
                }
                None => self.done = true,
            }
        }
    }
}

impl<C: Clock> Source for BagSource<'_, C> {
    async fn next(&mut self) -> Option<Paired> {
        let mut p = match self.pending.take() {
            Some(p) => p,
            None => self.next_paired()?,
        };
        if let Some(clock) = &self.clock {
            let now = clock.now_ns();
            let &mut (first_now, first_stamp) = self.first.get_or_insert((now, p.stamp_ns));
            let due = first_now.saturating_add(p.stamp_ns.saturating_sub(first_stamp).max(0));
            // A bag is played whole: a scan is never too late.
            if let Pace::Wait(w) = pace(due, now, Duration::MAX) {
                p.stamp_ns = due;
                // Kept while waiting, so that a cancelled call loses nothing.
                self.pending = Some(p);
                tokio::time::sleep(w).await;
                return self.pending.take();
            }
        }
        Some(p)
    }

    fn dropped(&self) -> u64 {
        self.intake.dropped()
    }
}
