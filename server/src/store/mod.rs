//! Durable storage: content-addressed immutable blobs plus subject and job metadata, behind one small
//! [`ObjectStore`] interface: a local directory ([`LocalDirStore`]) or an S3-compatible bucket
//! ([`s3::S3Store`]), chosen by [`StoreConfig`].
//!
//! Layout of the store (keys, not paths):
//! - `blobs/<sha256>` the raw bytes, `blobs/<sha256>.gz` and `blobs/<sha256>.br` precompressed variants;
//! - `subjects/<id>.json` one committed [`SubjectRecord`];
//! - `jobs/<id>.json` one [`JobRecord`].
//!
//! **Invariant:** a subject record is written only after every blob it names is durable, and a blob's
//! identity object is written only after its variants, so "the record exists" implies "its blobs exist" and
//! "`blobs/<hash>` exists" implies "every variant it had exists". A crash at any point leaves the old state
//! or the new one; blobs that no committed subject names are removed by [`Repository::open`].
//!
//! Everything here is synchronous; the HTTP layer calls it through `tokio::task::spawn_blocking` (the S3
//! store bridges to its async client on its own threads: see [`s3`]).
//!
//! **Shared stores.** Several server processes may use one S3 bucket at once ([`ObjectStore::is_shared`]).
//! There a repository never deletes a blob a record does not name on its own account (another replica's job
//! may be about to commit it) and never fails another process's jobs on open: the restart recovery runs
//! only on stores that one process owns, and orphan blobs (of jobs that failed, were cancelled or whose
//! replica died) are removed only by [`sweep`], at a replica's start, when no job runs anywhere, and only
//! once they are older than [`sweep::GRACE`]. A shared store also holds `leases/<job id>` ([`lease`]),
//! `claims/<kind>/<id>` (which job makes an id), `cancels/<job id>` (a cancel request from a replica that
//! does not run the job) and `sweep` (a running sweep's lease).

use std::collections::{BTreeSet, HashMap};
use std::fmt;
use std::fs::{self, File};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

pub mod fsutil;
pub mod lease;
pub mod moto;
pub mod s3;
pub mod sweep;

use fsutil::{write_atomic, write_new};

/// Longest key, in bytes (all key characters are ASCII).
const MAX_KEY_LEN: usize = 200;
/// Longest subject or job id.
const MAX_ID_LEN: usize = 64;
/// Blobs shorter than this get no precompressed variants: the headers would eat most of the gain.
const MIN_COMPRESS_LEN: usize = 1024;
/// Brotli quality for the precompressed variants: 9 compresses within a few percent of 11 at several
/// times the speed, which matters for multi-megabyte artifacts written inside a job.
const BROTLI_QUALITY: i32 = 9;
/// Brotli window, log2 bytes (22 = 4 MiB, the format's default).
const BROTLI_LGWIN: i32 = 22;
/// What [`Repository::open`] writes into jobs that were queued or running when the server stopped.
pub const INTERRUPTED_MESSAGE: &str = "interrupted by a server restart; submit it again";

// ---------------------------------------------------------------------------------------------------------
// Errors

/// What went wrong in the storage layer; see [`StorageError::kind`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum StorageErrorKind {
    /// A store key or a blob hash is not well formed.
    InvalidKey,
    /// A subject or job id is not well formed.
    InvalidId,
    /// The filesystem (or, later, the object store) failed; the message names the path and the OS error.
    Io,
    /// Stored metadata could not be parsed or contradicts itself.
    Corrupt,
    /// A subject names a blob that is not in the store.
    MissingBlob,
    /// A fault injected by a test through [`Repository::with_fault`].
    Injected,
    /// A record with this id exists already (records are created once and never replaced).
    Exists,
    /// The caller asked to stop (a cancelled job) while a blob was compressed; nothing of it was stored.
    Cancelled,
}

/// A storage error: a kind to match on and a lower-case message with context and a hint.
///
/// `Io` messages carry paths and OS errors; they are for the log, not for HTTP clients.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{message}")]
pub struct StorageError {
    /// What went wrong.
    pub kind: StorageErrorKind,
    /// What went wrong, in words, with a hint how to fix it.
    pub message: String,
}

impl StorageError {
    fn new(kind: StorageErrorKind, message: impl Into<String>) -> StorageError {
        StorageError { kind, message: message.into() }
    }

    fn io(what: &str, path: &Path, err: &io::Error) -> StorageError {
        StorageError::new(
            StorageErrorKind::Io,
            format!("error {what} '{}': {err}; check that the data directory is writable and not full", path.display()),
        )
    }
}

/// Shows untrusted text in a message: escaped, and cut short so that a huge id cannot flood the log.
fn shown(s: &str) -> String {
    const MAX_CHARS: usize = 80;
    let mut out: String = s.chars().take(MAX_CHARS).flat_map(char::escape_debug).collect();
    if s.chars().count() > MAX_CHARS {
        out.push_str("...");
    }
    out
}

// ---------------------------------------------------------------------------------------------------------
// Keys and ids

/// A validated store key: 1 to 200 characters of `a-z`, `0-9`, `.`, `_` and `-` in segments joined by
/// `/`; no empty segment, no segment that begins with `.` (so no `.` or `..`, and no collision with the
/// hidden temporary files of [`write_atomic`]).
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Key(String);

impl Key {
    /// Validates `s` as a key.
    pub fn new(s: &str) -> Result<Key, StorageError> {
        const RULE: &str = "keys are 1 to 200 characters of a-z, 0-9, '.', '_' and '-' in segments joined by '/', \
                            and no segment may be empty or begin with '.'";
        let bad = |why: String| {
            StorageError::new(StorageErrorKind::InvalidKey, format!("invalid key '{}': {why}; {RULE}", shown(s)))
        };
        if s.is_empty() {
            return Err(bad("it is empty".into()));
        }
        if s.len() > MAX_KEY_LEN {
            return Err(bad(format!("it is {} bytes long", s.len())));
        }
        if let Some(c) = s.chars().find(|c| !matches!(c, 'a'..='z' | '0'..='9' | '.' | '_' | '-' | '/')) {
            return Err(bad(format!("character '{}' is not allowed", c.escape_debug())));
        }
        for segment in s.split('/') {
            if segment.is_empty() {
                return Err(bad("it has an empty segment (a leading, trailing or doubled '/')".into()));
            }
            if segment.starts_with('.') {
                return Err(bad(format!("segment '{segment}' begins with '.'")));
            }
        }
        Ok(Key(s.to_owned()))
    }

    /// The key as text.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for Key {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// Checks a subject or job id: 1 to 64 characters of `a-z`, `0-9` and `-`, beginning with a letter or a
/// digit (`^[a-z0-9][a-z0-9-]{0,63}$`).
pub fn validate_id(id: &str) -> Result<(), StorageError> {
    const RULE: &str = "ids are 1 to 64 characters of a-z, 0-9 and '-', beginning with a letter or a digit";
    let bad = |why: String| {
        StorageError::new(StorageErrorKind::InvalidId, format!("invalid id '{}': {why}; {RULE}", shown(id)))
    };
    let Some(first) = id.chars().next() else {
        return Err(bad("it is empty".into()));
    };
    if id.len() > MAX_ID_LEN {
        return Err(bad(format!("it is {} bytes long", id.len())));
    }
    if let Some(c) = id.chars().find(|c| !matches!(c, 'a'..='z' | '0'..='9' | '-')) {
        return Err(bad(format!("character '{}' is not allowed", c.escape_debug())));
    }
    if first == '-' {
        return Err(bad("it begins with '-'".into()));
    }
    Ok(())
}

/// Checks a blob hash: 64 lowercase hexadecimal digits (a SHA-256).
pub fn validate_hash(hash: &str) -> Result<(), StorageError> {
    if hash.len() == 64 && hash.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f')) {
        return Ok(());
    }
    Err(StorageError::new(
        StorageErrorKind::InvalidKey,
        format!(
            "invalid blob hash '{}': a blob hash is the sha-256 of its bytes as 64 lowercase hex digits",
            shown(hash)
        ),
    ))
}

/// A fresh id: `prefix` followed by 16 lowercase hex digits derived from the time, the process id and a
/// process-wide counter (unique within a process; across processes a collision is as likely as a 64-bit
/// hash collision).
///
/// The result always passes [`validate_id`]: characters of `prefix` outside `a-z0-9-` are dropped, leading
/// `-` removed and the prefix cut to 48 characters.
pub fn new_id(prefix: &str) -> String {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let nanos = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos());
    let mut h = Sha256::new();
    h.update(nanos.to_le_bytes());
    h.update(std::process::id().to_le_bytes());
    h.update(n.to_le_bytes());
    let digest = h.finalize();
    let clean: String = prefix.chars().filter(|c| matches!(c, 'a'..='z' | '0'..='9' | '-')).collect();
    let clean = clean.trim_start_matches('-');
    let clean = &clean[..clean.len().min(MAX_ID_LEN - 16)];
    format!("{clean}{}", hex::encode(&digest[..8]))
}

/// Milliseconds since the Unix epoch (0 if the clock is set before 1970).
pub fn now_unix_ms() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| u64::try_from(d.as_millis()).unwrap_or(u64::MAX))
}

// ---------------------------------------------------------------------------------------------------------
// The object store interface and its local-directory implementation

/// The one small interface of a store ([`LocalDirStore`], [`s3::S3Store`]). Every write is atomic (readers
/// see the old object or the whole new one) and durable when it returns.
pub trait ObjectStore: Send + Sync + fmt::Debug + 'static {
    /// Writes `bytes` under `key`, replacing what was there.
    fn put(&self, key: &Key, bytes: &[u8]) -> Result<(), StorageError>;
    /// Writes `bytes` under `key` unless the key exists; returns `false` when it already existed (meant for
    /// content-addressed objects, where existing means equal).
    fn put_if_absent(&self, key: &Key, bytes: &[u8]) -> Result<bool, StorageError>;
    /// The object under `key`, or `None` when there is none.
    fn get(&self, key: &Key) -> Result<Option<Vec<u8>>, StorageError>;
    /// The size of the object under `key` without reading it, or `None` when there is none.
    fn len(&self, key: &Key) -> Result<Option<u64>, StorageError>;
    /// Every key that starts with `prefix` (like `"subjects/"`), sorted.
    fn list(&self, prefix: &str) -> Result<Vec<Key>, StorageError>;
    /// When the object under `key` was last written, in milliseconds since the Unix epoch by the store's
    /// clock, or `None` when there is none.
    fn modified_unix_ms(&self, key: &Key) -> Result<Option<u64>, StorageError>;
    /// Removes the object under `key`; an absent key is fine.
    fn delete(&self, key: &Key) -> Result<(), StorageError>;
    /// Whether other processes may use this store at the same time (an S3 bucket behind several replicas):
    /// then nothing in it is deleted or rewritten on the grounds that this process does not know it.
    fn is_shared(&self) -> bool {
        false
    }
}

/// Which store a server opens.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum StoreConfig {
    /// A [`LocalDirStore`] in the server's data directory (the default).
    #[default]
    LocalDir,
    /// An [`s3::S3Store`] (`--store s3://BUCKET/PREFIX`).
    S3(s3::S3Config),
}

impl StoreConfig {
    /// Opens the store: the local one in `data_dir`, or the bucket.
    pub fn open(&self, data_dir: &Path) -> Result<Arc<dyn ObjectStore>, StorageError> {
        Ok(match self {
            StoreConfig::LocalDir => Arc::new(LocalDirStore::open(data_dir)?),
            StoreConfig::S3(config) => Arc::new(s3::S3Store::open(config)?),
        })
    }

    /// Where the store is, for messages: the directory or `s3://BUCKET/PREFIX`.
    pub fn describe(&self, data_dir: &Path) -> String {
        match self {
            StoreConfig::LocalDir => format!("data directory {}", data_dir.display()),
            StoreConfig::S3(config) => format!("store {}", config.url()),
        }
    }
}

/// Number of lock stripes in [`LocalDirStore`]; writes to keys in different stripes run in parallel.
const N_LOCK_STRIPES: usize = 64;

/// An [`ObjectStore`] in a local directory: key `a/b` is the file `<root>/a/b`.
///
/// Writes go through [`write_atomic`]. Its temporary file name depends only on the target and the process
/// id, so two threads of one process writing the same key at once would share a temporary file; a striped
/// lock serialises writes per key to prevent that. One server process per data directory: [`open`] removes
/// the temporary files another live process might be writing.
///
/// [`open`]: LocalDirStore::open
pub struct LocalDirStore {
    root: PathBuf,
    stripes: Box<[Mutex<()>]>,
}

impl fmt::Debug for LocalDirStore {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("LocalDirStore").field("root", &self.root).finish_non_exhaustive()
    }
}

impl LocalDirStore {
    /// Opens (creating it if needed) the store in `root` and removes the temporary files that a crash in
    /// the middle of a write left anywhere under it.
    pub fn open(root: impl Into<PathBuf>) -> Result<LocalDirStore, StorageError> {
        let root = root.into();
        create_dirs_durably(&root)?;
        let removed = remove_temp_files(&root)?;
        if removed > 0 {
            tracing::info!(root = %root.display(), removed, "removed temporary files left by an interrupted write");
        }
        let stripes = (0..N_LOCK_STRIPES).map(|_| Mutex::new(())).collect();
        Ok(LocalDirStore { root, stripes })
    }

    /// The directory this store lives in.
    pub fn root(&self) -> &Path {
        &self.root
    }

    fn path(&self, key: &Key) -> PathBuf {
        // Keys are validated: every segment is a plain file name, so this stays under `root`.
        key.as_str().split('/').fold(self.root.clone(), |p, segment| p.join(segment))
    }

    fn lock(&self, key: &Key) -> std::sync::MutexGuard<'_, ()> {
        let idx = key.as_str().bytes().fold(0usize, |h, b| h.wrapping_mul(31).wrapping_add(usize::from(b)));
        // A panic while holding the guard leaves no broken state behind (the file write is atomic).
        self.stripes[idx % N_LOCK_STRIPES].lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    fn write(&self, key: &Key, bytes: &[u8]) -> Result<(), StorageError> {
        let path = self.path(key);
        if let Some(parent) = path.parent() {
            create_dirs_durably(parent)?;
        }
        write_atomic(&path, bytes).map_err(|e| StorageError::io("writing", &path, &e))
    }
}

/// Creates `dir` and its missing ancestors, fsyncing the parent of each directory it created so the new
/// directory entries survive a crash.
fn create_dirs_durably(dir: &Path) -> Result<(), StorageError> {
    if dir.is_dir() {
        return Ok(());
    }
    let missing: Vec<&Path> = dir.ancestors().take_while(|a| !a.as_os_str().is_empty() && !a.exists()).collect();
    fs::create_dir_all(dir).map_err(|e| StorageError::io("creating directory", dir, &e))?;
    for created in missing.iter().rev() {
        if let Some(parent) = created.parent() {
            sync_dir(parent)?;
        }
    }
    Ok(())
}

/// Fsyncs a directory; platforms that cannot open a directory are skipped, as in [`write_atomic`].
fn sync_dir(dir: &Path) -> Result<(), StorageError> {
    let dir = if dir.as_os_str().is_empty() { Path::new(".") } else { dir };
    if let Ok(d) = File::open(dir) {
        d.sync_all().map_err(|e| StorageError::io("syncing directory", dir, &e))?;
    }
    Ok(())
}

/// Whether `name` is a temporary file of [`write_atomic`] (`.<name>.tmp-<pid>`).
fn is_temp_name(name: &str) -> bool {
    name.starts_with('.') && name.contains(".tmp-")
}

/// Removes every temporary file under `dir`; returns how many.
fn remove_temp_files(dir: &Path) -> Result<usize, StorageError> {
    let mut removed = 0;
    let entries = fs::read_dir(dir).map_err(|e| StorageError::io("reading directory", dir, &e))?;
    for entry in entries {
        let entry = entry.map_err(|e| StorageError::io("reading directory", dir, &e))?;
        let path = entry.path();
        let file_type = entry.file_type().map_err(|e| StorageError::io("reading", &path, &e))?;
        if file_type.is_dir() {
            removed += remove_temp_files(&path)?;
        } else if file_type.is_file() && entry.file_name().to_str().is_some_and(is_temp_name) {
            fs::remove_file(&path).map_err(|e| StorageError::io("removing temporary file", &path, &e))?;
            removed += 1;
        }
    }
    if removed > 0 {
        sync_dir(dir)?;
    }
    Ok(removed)
}

/// Appends to `out` the key of every regular file under `dir` (whose key is `rel`); names that are not
/// valid keys (temporary files among them) are skipped.
fn collect_keys(dir: &Path, rel: &str, out: &mut Vec<Key>) -> Result<(), StorageError> {
    let entries = match fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(StorageError::io("reading directory", dir, &e)),
    };
    for entry in entries {
        let entry = entry.map_err(|e| StorageError::io("reading directory", dir, &e))?;
        let Some(name) = entry.file_name().to_str().map(str::to_owned) else { continue };
        let key = if rel.is_empty() { name } else { format!("{rel}/{name}") };
        let path = entry.path();
        let file_type = entry.file_type().map_err(|e| StorageError::io("reading", &path, &e))?;
        if file_type.is_dir() {
            if Key::new(&key).is_ok() {
                collect_keys(&path, &key, out)?;
            }
        } else if file_type.is_file()
            && let Ok(key) = Key::new(&key)
        {
            out.push(key);
        }
    }
    Ok(())
}

impl ObjectStore for LocalDirStore {
    fn put(&self, key: &Key, bytes: &[u8]) -> Result<(), StorageError> {
        let _guard = self.lock(key);
        self.write(key, bytes)
    }

    fn put_if_absent(&self, key: &Key, bytes: &[u8]) -> Result<bool, StorageError> {
        let _guard = self.lock(key);
        let path = self.path(key);
        if let Some(parent) = path.parent() {
            create_dirs_durably(parent)?;
        }
        write_new(&path, bytes).map_err(|e| StorageError::io("writing", &path, &e))
    }

    fn get(&self, key: &Key) -> Result<Option<Vec<u8>>, StorageError> {
        let path = self.path(key);
        match fs::read(&path) {
            Ok(bytes) => Ok(Some(bytes)),
            Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(StorageError::io("reading", &path, &e)),
        }
    }

    fn len(&self, key: &Key) -> Result<Option<u64>, StorageError> {
        let path = self.path(key);
        match fs::metadata(&path) {
            Ok(m) if m.is_file() => Ok(Some(m.len())),
            Ok(_) => Ok(None),
            Err(e) if matches!(e.kind(), io::ErrorKind::NotFound | io::ErrorKind::NotADirectory) => Ok(None),
            Err(e) => Err(StorageError::io("reading metadata of", &path, &e)),
        }
    }

    fn list(&self, prefix: &str) -> Result<Vec<Key>, StorageError> {
        // Walk only the directory the prefix names up to its last '/'; validating that part keeps the walk
        // under `root`.
        let dir_part = prefix.rfind('/').map_or("", |i| &prefix[..i]);
        let dir = if dir_part.is_empty() { self.root.clone() } else { self.path(&Key::new(dir_part)?) };
        let mut keys = Vec::new();
        collect_keys(&dir, dir_part, &mut keys)?;
        keys.retain(|k| k.as_str().starts_with(prefix));
        keys.sort();
        Ok(keys)
    }

    fn modified_unix_ms(&self, key: &Key) -> Result<Option<u64>, StorageError> {
        let path = self.path(key);
        match fs::metadata(&path).and_then(|m| m.modified()) {
            Ok(t) => {
                Ok(Some(t.duration_since(UNIX_EPOCH).map_or(0, |d| u64::try_from(d.as_millis()).unwrap_or(u64::MAX))))
            }
            Err(e) if matches!(e.kind(), io::ErrorKind::NotFound | io::ErrorKind::NotADirectory) => Ok(None),
            Err(e) => Err(StorageError::io("reading metadata of", &path, &e)),
        }
    }

    fn delete(&self, key: &Key) -> Result<(), StorageError> {
        let _guard = self.lock(key);
        let path = self.path(key);
        match fs::remove_file(&path) {
            Ok(()) => path.parent().map_or(Ok(()), sync_dir),
            Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(()),
            Err(e) => Err(StorageError::io("removing", &path, &e)),
        }
    }
}

// ---------------------------------------------------------------------------------------------------------
// Records

/// A content coding of a stored blob.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Encoding {
    /// The raw bytes.
    Identity,
    /// gzip (RFC 1952).
    Gzip,
    /// Brotli (RFC 7932).
    Brotli,
}

impl Encoding {
    /// The precompressed variants, in the order they are written and preferred.
    pub const VARIANTS: [Encoding; 2] = [Encoding::Brotli, Encoding::Gzip];

    /// What the variant's key adds to `blobs/<hash>`: `""`, `".gz"` or `".br"`.
    pub fn suffix(self) -> &'static str {
        match self {
            Encoding::Identity => "",
            Encoding::Gzip => ".gz",
            Encoding::Brotli => ".br",
        }
    }

    /// The `Content-Encoding` header value: `None` for identity, `"gzip"` or `"br"`.
    pub fn header_value(self) -> Option<&'static str> {
        match self {
            Encoding::Identity => None,
            Encoding::Gzip => Some("gzip"),
            Encoding::Brotli => Some("br"),
        }
    }
}

/// A stored blob: its content hash, size and media type, and which precompressed variants exist.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BlobRef {
    /// SHA-256 of the raw bytes, 64 lowercase hex digits.
    pub hash: String,
    /// Size of the raw bytes.
    pub bytes: u64,
    /// Media type of the raw bytes, e.g. `application/json`.
    pub media_type: String,
    /// The precompressed variants that exist besides [`Encoding::Identity`].
    pub encodings: Vec<Encoding>,
}

impl BlobRef {
    /// A strong ETag for the blob in `encoding`: the content hash, with the variant's suffix for a
    /// compressed variant (each coding is a different representation and needs its own strong validator).
    pub fn etag(&self, encoding: Encoding) -> String {
        format!("\"{}{}\"", self.hash, encoding.suffix())
    }
}

/// A named artifact of a subject (a model file, a texture) and the blob that holds it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ArtifactRef {
    /// The artifact's name within its subject.
    pub name: String,
    /// Where its bytes are.
    pub blob: BlobRef,
}

/// A committed subject: its artifacts and free-form metadata.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SubjectRecord {
    /// The subject id (see [`validate_id`]).
    pub id: String,
    /// A human-readable name.
    pub name: String,
    /// When the subject was created, milliseconds since the Unix epoch.
    pub created_unix_ms: u64,
    /// The subject's artifacts.
    pub artifacts: Vec<ArtifactRef>,
    /// Free-form metadata.
    pub meta: serde_json::Value,
}

/// A committed target: a character mesh bound to a subject, with the artifacts of its transfer. Stored as
/// JSON of the same shape as a [`SubjectRecord`], with a typed `meta`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TargetRecord {
    /// The target id (see [`validate_id`]).
    pub id: String,
    /// A human-readable name.
    pub name: String,
    /// When the target was created, milliseconds since the Unix epoch.
    pub created_unix_ms: u64,
    /// The target's artifacts (document, maps, albedo).
    pub artifacts: Vec<ArtifactRef>,
    /// What the transfer made.
    pub meta: TargetMeta,
}

/// What a target record says beside its artifacts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TargetMeta {
    /// The subject it is bound to.
    pub subject_id: String,
    /// Vertices of its mesh.
    pub n_vertices: u32,
    /// The transfer's report.
    pub report: gazeskin_shared::target::TransferReport,
    /// Its textures, in the order of the artifacts that hold them.
    pub textures: Vec<gazeskin_shared::texture::TextureInfo>,
}

/// Where a job is in its life.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JobState {
    /// Waiting to run.
    Queued,
    /// Running.
    Running,
    /// Finished successfully.
    Succeeded,
    /// Finished with an error.
    Failed,
    /// Stopped on request.
    Cancelled,
}

impl JobState {
    /// Whether the job has finished (succeeded, failed or was cancelled) and will not change again.
    pub fn is_terminal(self) -> bool {
        matches!(self, JobState::Succeeded | JobState::Failed | JobState::Cancelled)
    }
}

/// A job (fitting, baking) and its progress.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobRecord {
    /// The job id (see [`validate_id`]).
    pub id: String,
    /// What the job does, e.g. `"fit"`.
    pub kind: String,
    /// The subject the job works on or produces, once known.
    pub subject_id: Option<String>,
    /// Where the job is in its life.
    pub state: JobState,
    /// The current stage, in words.
    pub stage: String,
    /// Progress within the job, 0 to 1.
    pub fraction: f32,
    /// Why the job failed, when it did.
    pub error: Option<String>,
    /// When the job was created, milliseconds since the Unix epoch.
    pub created_unix_ms: u64,
    /// When the job record last changed, milliseconds since the Unix epoch.
    pub updated_unix_ms: u64,
}

// ---------------------------------------------------------------------------------------------------------
// The repository

/// Where a test injects a crash.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FaultPoint {
    /// In [`Repository::commit_subject`], after the blobs are checked and right before the metadata write.
    AfterBlobsBeforeMetadata,
    /// In [`Repository::put_job`], right before the job record is written.
    BeforeJobUpdate,
}

/// What an injected fault does.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FaultAction {
    /// Return a [`StorageErrorKind::Injected`] error.
    Error,
    /// `std::process::abort()`: a crash test that kills a real server process.
    Abort,
}

/// What [`Repository::open`] found and repaired.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RecoveryReport {
    /// Number of committed subjects that loaded.
    pub subjects: usize,
    /// Ids of the jobs that were queued or running and are now failed.
    pub interrupted_jobs: Vec<String>,
    /// Number of blobs (counting a blob and its variants once) that no committed subject named, removed.
    /// Zero whenever `corrupt_records` names a subject record: its blobs cannot be told from orphans.
    pub orphan_blobs_removed: usize,
    /// Keys of metadata records that could not be read; they are skipped and left in place for repair.
    pub corrupt_records: Vec<String>,
}

/// Subjects, jobs and blobs on top of an [`ObjectStore`].
#[derive(Clone, Debug)]
pub struct Repository {
    store: Arc<dyn ObjectStore>,
    fault: Option<(FaultPoint, FaultAction)>,
    /// Blobs that a [`BlobStage`] holds and has not committed, counted per hash over all stages (shared by
    /// clones). A stage that ends uncommitted deletes its blobs under this lock unless another stage holds
    /// them or a committed record names them.
    staged: Arc<Mutex<HashMap<String, usize>>>,
    /// On a shared store: the leases of the unfinished jobs this process wrote (see [`lease`]).
    leases: Option<Arc<lease::Leases>>,
}

/// The blobs of one job on their way to a record: [`BlobStage::put`] stores them, and
/// [`BlobStage::commit_subject`] or [`BlobStage::commit_target`] commits the record that names them. A stage
/// dropped without a commit (the job was cancelled or failed, or the commit failed) deletes the blobs it
/// stored that nothing else holds or names, so a cancelled or failed job leaves no artifacts; a crash in
/// between leaves them to the orphan sweep of [`Repository::open`]. On a shared store the stage deletes
/// nothing and such blobs wait for [`sweep`] (see the module docs).
#[derive(Debug)]
pub struct BlobStage<'a> {
    repo: &'a Repository,
    hashes: Vec<String>,
}

impl BlobStage<'_> {
    /// Stores `bytes` like [`Repository::put_blob`] and holds the blob for this stage.
    pub fn put(&mut self, bytes: &[u8], media_type: &str) -> Result<BlobRef, StorageError> {
        self.put_or_stop(bytes, media_type, &|| false)
    }

    /// [`BlobStage::put`], failing with [`StorageErrorKind::Cancelled`] once `stop` returns true (checked
    /// between pieces of the compression, the slow part of a large blob).
    pub fn put_or_stop(
        &mut self,
        bytes: &[u8],
        media_type: &str,
        stop: &dyn Fn() -> bool,
    ) -> Result<BlobRef, StorageError> {
        let hash = hex::encode(Sha256::digest(bytes));
        // Held before it is stored: a stage ending elsewhere must not delete it between the two.
        *self.repo.staged_map().entry(hash.clone()).or_insert(0) += 1;
        self.hashes.push(hash);
        self.repo.put_blob_or_stop(bytes, media_type, stop)
    }

    /// Commits a subject record (see [`Repository::commit_subject`]); its blobs are then named by it.
    pub fn commit_subject(self, record: &SubjectRecord) -> Result<(), StorageError> {
        self.repo.commit_subject(record)
    }

    /// Commits a target record (see [`Repository::commit_target`]); its blobs are then named by it.
    pub fn commit_target(self, record: &TargetRecord) -> Result<(), StorageError> {
        self.repo.commit_target(record)
    }
}

impl Drop for BlobStage<'_> {
    fn drop(&mut self) {
        if let Err(e) = self.repo.release_staged(&self.hashes) {
            tracing::warn!(error = %e, "could not remove the blobs of an uncommitted job; the next start removes them");
        }
    }
}

const SUBJECTS_PREFIX: &str = "subjects/";
/// Target (character bound to a subject) records share the subject record type under their own prefix.
const TARGETS_PREFIX: &str = "targets/";
const JOBS_PREFIX: &str = "jobs/";
const BLOBS_PREFIX: &str = "blobs/";
/// Claims of the jobs running on a shared store: `claims/<kind>/<id>` holds the id of the job making `id`.
const CLAIMS_PREFIX: &str = "claims/";
/// Cancel requests on a shared store: `cancels/<job id>` exists from a `DELETE` on a replica that does not
/// run the job until the job's final record.
const CANCELS_PREFIX: &str = "cancels/";

/// Parses a `GAZESKIN_FAULT` value.
fn parse_fault(value: &str) -> Option<(FaultPoint, FaultAction)> {
    match value {
        "after-blobs-abort" => Some((FaultPoint::AfterBlobsBeforeMetadata, FaultAction::Abort)),
        "after-blobs-error" => Some((FaultPoint::AfterBlobsBeforeMetadata, FaultAction::Error)),
        "before-job-update-abort" => Some((FaultPoint::BeforeJobUpdate, FaultAction::Abort)),
        _ => None,
    }
}

fn blob_key(hash: &str, encoding: Encoding) -> Result<Key, StorageError> {
    validate_hash(hash)?;
    Key::new(&format!("{BLOBS_PREFIX}{hash}{}", encoding.suffix()))
}

/// The id in a metadata key `<prefix><id>.json`, if it is one.
fn id_of_key<'a>(key: &'a Key, prefix: &str) -> Option<&'a str> {
    key.as_str().strip_prefix(prefix)?.strip_suffix(".json").filter(|id| validate_id(id).is_ok())
}

/// Bytes compressed between two checks of a `stop` function: a few milliseconds of gzip -9 or brotli q9.
const COMPRESS_PIECE: usize = 64 << 10;

/// The error a compression stopped by its caller returns (see [`StorageErrorKind::Cancelled`]).
fn stopped() -> io::Error {
    io::Error::other("stopped by the caller")
}

fn gzip(bytes: &[u8], stop: &dyn Fn() -> bool) -> io::Result<Vec<u8>> {
    let mut enc = flate2::write::GzEncoder::new(Vec::with_capacity(bytes.len() / 2), flate2::Compression::best());
    for piece in bytes.chunks(COMPRESS_PIECE) {
        if stop() {
            return Err(stopped());
        }
        enc.write_all(piece)?;
    }
    enc.finish()
}

/// A reader of `bytes` that fails once `stop` returns true, so that a compressor reading it stops.
struct StoppableReader<'a> {
    bytes: &'a [u8],
    stop: &'a dyn Fn() -> bool,
}

impl io::Read for StoppableReader<'_> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        if (self.stop)() {
            return Err(stopped());
        }
        let n = buf.len().min(self.bytes.len()).min(COMPRESS_PIECE);
        buf[..n].copy_from_slice(&self.bytes[..n]);
        self.bytes = &self.bytes[n..];
        Ok(n)
    }
}

fn brotli(bytes: &[u8], stop: &dyn Fn() -> bool) -> io::Result<Vec<u8>> {
    let params =
        brotli::enc::BrotliEncoderParams { quality: BROTLI_QUALITY, lgwin: BROTLI_LGWIN, ..Default::default() };
    let mut out = Vec::with_capacity(bytes.len() / 2);
    brotli::enc::BrotliCompress(&mut StoppableReader { bytes, stop }, &mut out, &params)?;
    Ok(out)
}

/// Whether a compressed variant is worth keeping: at least 10 % smaller than the raw bytes.
fn worth_keeping(compressed: usize, raw: usize) -> bool {
    compressed.saturating_mul(10) <= raw.saturating_mul(9)
}

impl Repository {
    /// Opens the repository on `store` and recovers from a crash: every queued or running job becomes
    /// failed with [`INTERRUPTED_MESSAGE`] (written back durably), blobs that no committed subject names are
    /// removed, and metadata that cannot be parsed is reported and skipped (never deleted, never fatal).
    /// On a shared store ([`ObjectStore::is_shared`]) jobs are left as they are and blobs are swept only as
    /// [`Repository::sweep_shared`] allows (see the module docs).
    pub fn open(store: Arc<dyn ObjectStore>) -> Result<(Repository, RecoveryReport), StorageError> {
        let leases = store.is_shared().then(|| lease::Leases::start(store.clone()));
        let repo = Repository { store, fault: None, staged: Arc::default(), leases };
        let mut report = RecoveryReport::default();

        let (mut subjects, corrupt_subjects) = repo.load_all::<SubjectRecord>(SUBJECTS_PREFIX, |s| &s.id)?;
        report.subjects = subjects.len();
        let (targets, corrupt_targets) = repo.load_all::<SubjectRecord>(TARGETS_PREFIX, |s| &s.id)?;
        let (jobs, corrupt_jobs) = repo.load_all::<JobRecord>(JOBS_PREFIX, |j| &j.id)?;
        let subjects_unreadable = !corrupt_subjects.is_empty() || !corrupt_targets.is_empty();
        report.corrupt_records = corrupt_subjects.into_iter().chain(corrupt_targets).chain(corrupt_jobs).collect();
        // Targets' blobs are referenced just like subjects' for the orphan sweep below.
        subjects.extend(targets);
        for key in &report.corrupt_records {
            tracing::warn!(%key, "skipping a metadata record that cannot be read; repair or remove it by hand");
        }

        let shared = repo.store.is_shared();
        let now = now_unix_ms();
        for mut job in jobs {
            // On a shared store a job that is not finished may be running on another replica.
            if job.state.is_terminal() || shared {
                continue;
            }
            job.state = JobState::Failed;
            job.error = Some(INTERRUPTED_MESSAGE.to_owned());
            job.updated_unix_ms = now;
            repo.write_job(&job)?;
            report.interrupted_jobs.push(job.id);
        }

        if shared {
            // Only while no job runs anywhere, and only blobs past the grace period (see `sweep`).
            match repo.sweep_shared(sweep::GRACE) {
                Ok(swept) => {
                    report.orphan_blobs_removed = swept.removed;
                    if let Some(why) = swept.skipped {
                        tracing::info!(%why, "shared store: orphan blobs not swept at this start");
                    }
                }
                Err(e) => {
                    tracing::warn!(error = %e, "shared store: the sweep of orphan blobs failed; the next start tries again")
                }
            }
        } else if subjects_unreadable {
            tracing::warn!("keeping unreferenced blobs: a subject record cannot be read and may name them");
        } else {
            report.orphan_blobs_removed = repo.remove_orphan_blobs(&subjects)?;
        }
        tracing::info!(
            subjects = report.subjects,
            interrupted_jobs = report.interrupted_jobs.len(),
            orphan_blobs_removed = report.orphan_blobs_removed,
            corrupt_records = report.corrupt_records.len(),
            "opened repository"
        );
        Ok((repo, report))
    }

    /// The same repository with a fault injected at `point` (tests only).
    pub fn with_fault(self, point: FaultPoint, action: FaultAction) -> Repository {
        Repository { fault: Some((point, action)), ..self }
    }

    /// Test-only hook: the fault named by the environment variable `GAZESKIN_FAULT`
    /// (`after-blobs-abort`, `after-blobs-error` or `before-job-update-abort`); `None` for anything else.
    /// A crash test sets it on a server process it then expects to die; production never sets it.
    pub fn fault_from_env() -> Option<(FaultPoint, FaultAction)> {
        std::env::var("GAZESKIN_FAULT").ok().and_then(|v| parse_fault(&v))
    }

    /// The store underneath.
    pub fn store(&self) -> &Arc<dyn ObjectStore> {
        &self.store
    }

    fn check_fault(&self, point: FaultPoint) -> Result<(), StorageError> {
        match self.fault {
            Some((p, FaultAction::Error)) if p == point => Err(StorageError::new(
                StorageErrorKind::Injected,
                format!("injected fault at {point:?}; this only happens in tests that ask for it"),
            )),
            Some((p, FaultAction::Abort)) if p == point => {
                tracing::error!(?point, "aborting the process at an injected fault");
                std::process::abort()
            }
            _ => Ok(()),
        }
    }

    /// A new [`BlobStage`] for the blobs of one record.
    pub fn stage(&self) -> BlobStage<'_> {
        BlobStage { repo: self, hashes: Vec::new() }
    }

    fn staged_map(&self) -> std::sync::MutexGuard<'_, HashMap<String, usize>> {
        // The map holds plain counts; a panic elsewhere while it was locked leaves it consistent.
        self.staged.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Lets go of a stage's blobs: each hash's count drops, and a blob that no stage holds any more and no
    /// committed record names is deleted (identity first, as in the orphan sweep). When a record cannot be
    /// read, nothing is deleted: it may name them.
    fn release_staged(&self, hashes: &[String]) -> Result<(), StorageError> {
        if hashes.is_empty() {
            return Ok(());
        }
        let mut staged = self.staged_map();
        let mut free = Vec::new();
        for hash in hashes {
            if let Some(count) = staged.get_mut(hash) {
                *count -= 1;
                if *count == 0 {
                    staged.remove(hash);
                    free.push(hash.as_str());
                }
            }
        }
        // On a shared store another replica's stage may hold the same blob (same bytes, same hash) and be
        // about to commit a record naming it: deleting it could leave that record naming a missing blob.
        if free.is_empty() || self.store.is_shared() {
            return Ok(());
        }
        let (subjects, bad_subjects) = self.load_all::<SubjectRecord>(SUBJECTS_PREFIX, |s| &s.id)?;
        let (targets, bad_targets) = self.load_all::<SubjectRecord>(TARGETS_PREFIX, |s| &s.id)?;
        if !bad_subjects.is_empty() || !bad_targets.is_empty() {
            return Ok(());
        }
        let named: BTreeSet<&str> =
            subjects.iter().chain(&targets).flat_map(|s| s.artifacts.iter().map(|a| a.blob.hash.as_str())).collect();
        let mut removed = 0;
        for hash in free.into_iter().filter(|h| !named.contains(h)) {
            for encoding in [Encoding::Identity, Encoding::Brotli, Encoding::Gzip] {
                self.store.delete(&blob_key(hash, encoding)?)?;
            }
            removed += 1;
        }
        if removed > 0 {
            tracing::info!(n_blobs = removed, "removed the blobs of a job that did not commit");
        }
        Ok(())
    }

    /// Stores `bytes` as a content-addressed blob under `blobs/<hash>`, with `blobs/<hash>.gz` and
    /// `blobs/<hash>.br` when the blob is at least 1024 bytes and the variant at least 10 % smaller.
    /// Variants are written before the identity blob; storing the same bytes again writes nothing.
    pub fn put_blob(&self, bytes: &[u8], media_type: &str) -> Result<BlobRef, StorageError> {
        self.put_blob_or_stop(bytes, media_type, &|| false)
    }

    /// [`Repository::put_blob`], failing with [`StorageErrorKind::Cancelled`] (and storing nothing of this
    /// blob's) once `stop` returns true during the compression.
    pub fn put_blob_or_stop(
        &self,
        bytes: &[u8],
        media_type: &str,
        stop: &dyn Fn() -> bool,
    ) -> Result<BlobRef, StorageError> {
        let hash = hex::encode(Sha256::digest(bytes));
        let mut blob =
            BlobRef { hash, bytes: bytes.len() as u64, media_type: media_type.to_owned(), encodings: Vec::new() };
        let identity = blob_key(&blob.hash, Encoding::Identity)?;
        if self.store.len(&identity)?.is_some() {
            // Already stored; the identity blob is written last, so its variants are complete.
            for encoding in Encoding::VARIANTS {
                if self.store.len(&blob_key(&blob.hash, encoding)?)?.is_some() {
                    blob.encodings.push(encoding);
                }
            }
            return Ok(blob);
        }
        if bytes.len() >= MIN_COMPRESS_LEN {
            for encoding in Encoding::VARIANTS {
                let compressed = match encoding {
                    Encoding::Gzip => gzip(bytes, stop),
                    Encoding::Brotli => brotli(bytes, stop),
                    Encoding::Identity => continue,
                }
                .map_err(|e| {
                    let kind = if stop() { StorageErrorKind::Cancelled } else { StorageErrorKind::Io };
                    StorageError::new(kind, format!("error compressing blob {}: {e}", blob.hash))
                })?;
                if worth_keeping(compressed.len(), bytes.len()) {
                    self.store.put_if_absent(&blob_key(&blob.hash, encoding)?, &compressed)?;
                    blob.encodings.push(encoding);
                }
            }
        }
        self.store.put_if_absent(&identity, bytes)?;
        Ok(blob)
    }

    /// The blob `hash` in `encoding`, or `None` when it (or that variant) is not stored. The hash is
    /// validated before the store is touched.
    pub fn blob(&self, hash: &str, encoding: Encoding) -> Result<Option<Vec<u8>>, StorageError> {
        self.store.get(&blob_key(hash, encoding)?)
    }

    /// The size of blob `hash` in `encoding`, or `None` when it is not stored.
    pub fn blob_len(&self, hash: &str, encoding: Encoding) -> Result<Option<u64>, StorageError> {
        self.store.len(&blob_key(hash, encoding)?)
    }

    /// Commits a subject: checks its id and that every blob (and variant) it names is stored with the right
    /// size, then creates `subjects/<id>.json` atomically; a record of the same id is never replaced (the
    /// commit fails with [`StorageErrorKind::Exists`]).
    /// Nothing is written when a check fails.
    pub fn commit_subject(&self, record: &SubjectRecord) -> Result<(), StorageError> {
        self.commit_record(SUBJECTS_PREFIX, &record.id, &record.artifacts, record)
    }

    /// Commits a target record (a character bound to a subject), with the same guarantees as
    /// [`Repository::commit_subject`].
    pub fn commit_target(&self, record: &TargetRecord) -> Result<(), StorageError> {
        self.commit_record(TARGETS_PREFIX, &record.id, &record.artifacts, record)
    }

    /// Every committed target, sorted by creation time, then id.
    pub fn targets(&self) -> Result<Vec<TargetRecord>, StorageError> {
        let (mut targets, _) = self.load_all::<TargetRecord>(TARGETS_PREFIX, |s| &s.id)?;
        targets.sort_by(|a, b| a.created_unix_ms.cmp(&b.created_unix_ms).then_with(|| a.id.cmp(&b.id)));
        Ok(targets)
    }

    /// The committed target `id`, if any.
    pub fn target(&self, id: &str) -> Result<Option<TargetRecord>, StorageError> {
        self.load_one(TARGETS_PREFIX, id, |s: &TargetRecord| &s.id)
    }

    fn commit_record<R: Serialize>(
        &self,
        prefix: &str,
        id: &str,
        artifacts: &[ArtifactRef],
        record: &R,
    ) -> Result<(), StorageError> {
        validate_id(id)?;
        for artifact in artifacts {
            let blob = &artifact.blob;
            let missing = |encoding: Encoding| {
                StorageError::new(
                    StorageErrorKind::MissingBlob,
                    format!(
                        "subject '{}' artifact '{}' names blob {}{} that is not stored; store it with put_blob first",
                        id,
                        shown(&artifact.name),
                        blob.hash,
                        encoding.suffix()
                    ),
                )
            };
            match self.blob_len(&blob.hash, Encoding::Identity)? {
                None => return Err(missing(Encoding::Identity)),
                Some(len) if len != blob.bytes => {
                    return Err(StorageError::new(
                        StorageErrorKind::Corrupt,
                        format!(
                            "subject '{}' artifact '{}' says blob {} has {} bytes but the store holds {len}; \
                             use the BlobRef that put_blob returned",
                            id,
                            shown(&artifact.name),
                            blob.hash,
                            blob.bytes
                        ),
                    ));
                }
                Some(_) => {}
            }
            for &encoding in &blob.encodings {
                if self.blob_len(&blob.hash, encoding)?.is_none() {
                    return Err(missing(encoding));
                }
            }
        }
        let bytes = serde_json::to_vec_pretty(record).map_err(|e| {
            StorageError::new(StorageErrorKind::Corrupt, format!("error serialising record '{id}': {e}"))
        })?;
        self.check_fault(FaultPoint::AfterBlobsBeforeMetadata)?;
        // Created once: of two jobs that got the same id past every earlier check (two replicas, say), the
        // second fails here and replaces nothing.
        if !self.store.put_if_absent(&Self::record_key(prefix, id)?, &bytes)? {
            let what = prefix.trim_end_matches("s/");
            return Err(StorageError::new(
                StorageErrorKind::Exists,
                format!("{what} {id:?} exists: another upload with this id was stored first; choose another id"),
            ));
        }
        Ok(())
    }

    /// Every committed subject, sorted by creation time, then id. Records that cannot be read are skipped
    /// (and logged); [`Repository::open`] reports them.
    pub fn subjects(&self) -> Result<Vec<SubjectRecord>, StorageError> {
        let (mut subjects, corrupt) = self.load_all::<SubjectRecord>(SUBJECTS_PREFIX, |s| &s.id)?;
        for key in corrupt {
            tracing::warn!(%key, "skipping a subject record that cannot be read");
        }
        subjects.sort_by(|a, b| (a.created_unix_ms, &a.id).cmp(&(b.created_unix_ms, &b.id)));
        Ok(subjects)
    }

    /// The committed subject `id`, or `None` when there is none.
    pub fn subject(&self, id: &str) -> Result<Option<SubjectRecord>, StorageError> {
        self.load_one(SUBJECTS_PREFIX, id, |s: &SubjectRecord| &s.id)
    }

    /// Writes a job record atomically, replacing an earlier record of the same id.
    ///
    /// On a shared store an unfinished job's lease is written first and a finished job's lease and cancel
    /// request (see [`Repository::request_cancel`]) are removed after its record, so a reader never finds a
    /// live job without its lease. What the job makes is claimed separately, by [`Repository::claim`].
    pub fn put_job(&self, job: &JobRecord) -> Result<(), StorageError> {
        validate_id(&job.id)?;
        if let Some(subject_id) = &job.subject_id {
            validate_id(subject_id)?;
        }
        self.check_fault(FaultPoint::BeforeJobUpdate)?;
        let leases = self.leases.as_ref();
        if let Some(leases) = leases.filter(|_| !job.state.is_terminal()) {
            leases.hold(&job.id)?;
        }
        self.write_job(job)?;
        if let Some(leases) = leases.filter(|_| job.state.is_terminal()) {
            leases.release(&job.id);
            if let Err(e) = Self::cancel_key(&job.id).and_then(|key| self.store.delete(&key)) {
                tracing::warn!(error = %e, job = %job.id, "cannot remove a finished job's cancel request");
            }
        }
        Ok(())
    }

    /// Claims what `job` makes (`claims/<kind>/<subject_id>`, a conditional create) after its first record
    /// is written by [`Repository::put_job`]: on a shared store, of two replicas starting jobs for one id at
    /// the same moment the second fails here with [`StorageErrorKind::Exists`] (409), its record and lease
    /// removed, instead of running the whole job to fail at its commit. The claim only answers early: a
    /// record's own conditional create stays what keeps ids unique. One process's store needs no claim (the
    /// job manager reserves ids in memory), so there this does nothing.
    pub fn claim(&self, job: &JobRecord) -> Result<(), StorageError> {
        let Some(resource) = job.subject_id.as_deref().filter(|_| self.store.is_shared()) else {
            return Ok(());
        };
        let Err(e) = self.claim_resource(&job.kind, resource, &job.id) else {
            return Ok(());
        };
        if let Err(d) = self.store.delete(&Self::record_key(JOBS_PREFIX, &job.id)?) {
            tracing::warn!(error = %d, job = %job.id, "cannot remove the record of a job that did not start");
        }
        if let Some(leases) = &self.leases {
            leases.release(&job.id);
        }
        Err(e)
    }

    /// Claims `resource` for job `job_id`: created when there is no claim, taken over when the claiming job
    /// has ended, is gone, or its lease ran out (its replica died: see [`lease`]); otherwise
    /// [`StorageErrorKind::Exists`]. Two replicas taking over one stale claim at once may
    /// both start: then the record's conditional create lets one of them commit.
    fn claim_resource(&self, kind: &str, resource: &str, job_id: &str) -> Result<(), StorageError> {
        let key = Key::new(&format!("{CLAIMS_PREFIX}{kind}/{resource}"))?;
        if self.store.put_if_absent(&key, job_id.as_bytes())? {
            return Ok(());
        }
        let holder = self.store.get(&key)?.map(|b| String::from_utf8_lossy(&b).into_owned()).unwrap_or_default();
        // The holder wrote its record before its claim, so a live holder's record is there to read.
        let live = validate_id(&holder)
            .is_ok()
            .then(|| self.job(&holder).ok().flatten())
            .flatten()
            .filter(|j| !j.state.is_terminal());
        if live.is_some() {
            let what = kind.rsplit('_').next().unwrap_or(kind);
            return Err(StorageError::new(
                StorageErrorKind::Exists,
                format!(
                    "{what} {resource:?} is being made by job {holder} on this or another server; wait for it \
                     to end (GET /api/jobs/{holder}) or choose another id"
                ),
            ));
        }
        self.store.put(&key, job_id.as_bytes())
    }

    fn write_job(&self, job: &JobRecord) -> Result<(), StorageError> {
        let bytes = serde_json::to_vec_pretty(job).map_err(|e| {
            StorageError::new(StorageErrorKind::Corrupt, format!("error serialising job '{}': {e}", job.id))
        })?;
        self.store.put(&Self::record_key(JOBS_PREFIX, &job.id)?, &bytes)
    }

    fn cancel_key(job_id: &str) -> Result<Key, StorageError> {
        validate_id(job_id)?;
        Key::new(&format!("{CANCELS_PREFIX}{job_id}"))
    }

    /// Asks the replica running job `job_id` to stop it (the job runs elsewhere on a shared store): writes
    /// `cancels/<job_id>`, which that replica's job polls ([`Repository::cancel_requested`]) and which its
    /// final record removes. True when the request stands; false when the job has ended (or is unknown) by
    /// the time the request is written (the request is then removed again), and always on a store one
    /// process owns, where no other process runs jobs.
    pub fn request_cancel(&self, job_id: &str) -> Result<bool, StorageError> {
        if !self.store.is_shared() {
            return Ok(false);
        }
        let key = Self::cancel_key(job_id)?;
        self.store.put(&key, now_unix_ms().to_string().as_bytes())?;
        // Read after the write: a job that ended before it would never remove the request, so remove it
        // here. One that ends after this read removes it with its final record.
        if self.job(job_id)?.is_some_and(|j| !j.state.is_terminal()) {
            return Ok(true);
        }
        self.store.delete(&key)?;
        Ok(false)
    }

    /// Whether another replica asked to stop job `job_id` ([`Repository::request_cancel`]); always false on
    /// a store one process owns.
    pub fn cancel_requested(&self, job_id: &str) -> Result<bool, StorageError> {
        if !self.store.is_shared() {
            return Ok(false);
        }
        Ok(self.store.len(&Self::cancel_key(job_id)?)?.is_some())
    }

    /// The job `id`, or `None` when there is none. On a shared store an unfinished job whose lease ran out
    /// reads as failed ([`lease::STOPPED_MESSAGE`]).
    pub fn job(&self, id: &str) -> Result<Option<JobRecord>, StorageError> {
        let job = self.load_one(JOBS_PREFIX, id, |j: &JobRecord| &j.id)?;
        job.map(|j| self.judged(j)).transpose()
    }

    /// A stored job as this process should report it: see [`lease::Leases::judge`].
    fn judged(&self, job: JobRecord) -> Result<JobRecord, StorageError> {
        match self.leases {
            Some(_) => lease::Leases::judge(self.store.as_ref(), job),
            None => Ok(job),
        }
    }

    /// Every job, sorted by creation time, then id. Records that cannot be read are skipped (and logged).
    pub fn jobs(&self) -> Result<Vec<JobRecord>, StorageError> {
        let (jobs, corrupt) = self.load_all::<JobRecord>(JOBS_PREFIX, |j| &j.id)?;
        for key in corrupt {
            tracing::warn!(%key, "skipping a job record that cannot be read");
        }
        let mut jobs = jobs.into_iter().map(|j| self.judged(j)).collect::<Result<Vec<_>, _>>()?;
        jobs.sort_by(|a, b| (a.created_unix_ms, &a.id).cmp(&(b.created_unix_ms, &b.id)));
        Ok(jobs)
    }

    fn record_key(prefix: &str, id: &str) -> Result<Key, StorageError> {
        validate_id(id)?;
        Key::new(&format!("{prefix}{id}.json"))
    }

    /// Parses one record; `Corrupt` when it is not valid JSON of type `T` or names another id.
    fn parse<T: for<'de> Deserialize<'de>>(
        key: &Key,
        id: &str,
        bytes: &[u8],
        id_of: impl Fn(&T) -> &String,
    ) -> Result<T, StorageError> {
        let corrupt = |why: String| {
            StorageError::new(
                StorageErrorKind::Corrupt,
                format!("corrupt record {key}: {why}; repair or remove the file"),
            )
        };
        let record: T = serde_json::from_slice(bytes).map_err(|e| corrupt(e.to_string()))?;
        if id_of(&record) != id {
            return Err(corrupt(format!("it holds id '{}'", shown(id_of(&record)))));
        }
        Ok(record)
    }

    fn load_one<T: for<'de> Deserialize<'de>>(
        &self,
        prefix: &str,
        id: &str,
        id_of: impl Fn(&T) -> &String,
    ) -> Result<Option<T>, StorageError> {
        let key = Self::record_key(prefix, id)?;
        match self.store.get(&key)? {
            Some(bytes) => Self::parse(&key, id, &bytes, id_of).map(Some),
            None => Ok(None),
        }
    }

    /// Every record under `prefix`, and the keys of those that cannot be read.
    fn load_all<T: for<'de> Deserialize<'de>>(
        &self,
        prefix: &str,
        id_of: impl Fn(&T) -> &String,
    ) -> Result<(Vec<T>, Vec<String>), StorageError> {
        let mut records = Vec::new();
        let mut corrupt = Vec::new();
        for key in self.store.list(prefix)? {
            let Some(id) = id_of_key(&key, prefix) else { continue };
            // A record deleted between list and get is simply gone.
            let Some(bytes) = self.store.get(&key)? else { continue };
            match Self::parse(&key, id, &bytes, &id_of) {
                Ok(record) => records.push(record),
                Err(_) => corrupt.push(key.as_str().to_owned()),
            }
        }
        Ok((records, corrupt))
    }

    /// Removes every blob (identity first, then its variants) whose hash no subject in `subjects` names;
    /// returns how many blobs.
    fn remove_orphan_blobs(&self, subjects: &[SubjectRecord]) -> Result<usize, StorageError> {
        let referenced: BTreeSet<&str> =
            subjects.iter().flat_map(|s| s.artifacts.iter().map(|a| a.blob.hash.as_str())).collect();
        let mut orphans: BTreeSet<String> = BTreeSet::new();
        for key in self.store.list(BLOBS_PREFIX)? {
            let name = &key.as_str()[BLOBS_PREFIX.len()..];
            let hash = [".gz", ".br"].iter().find_map(|s| name.strip_suffix(s)).unwrap_or(name);
            if validate_hash(hash).is_ok() && !referenced.contains(hash) {
                orphans.insert(hash.to_owned());
            }
        }
        for hash in &orphans {
            // Identity first: while it exists, its variants must too.
            for encoding in [Encoding::Identity, Encoding::Brotli, Encoding::Gzip] {
                self.store.delete(&blob_key(hash, encoding)?)?;
            }
        }
        if !orphans.is_empty() {
            tracing::info!(n_blobs = orphans.len(), "removed blobs that no committed subject names");
        }
        Ok(orphans.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Read;

    /// A fresh directory per test, removed when the test ends (pass or fail).
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(name: &str) -> TempDir {
            static N: AtomicU64 = AtomicU64::new(0);
            let n = N.fetch_add(1, Ordering::Relaxed);
            let dir = std::env::temp_dir().join(format!("gazeskin-storage-{name}-{}-{n}", std::process::id()));
            let _ = fs::remove_dir_all(&dir);
            TempDir(dir)
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = fs::remove_dir_all(&self.0);
        }
    }

    fn open(dir: &TempDir) -> (Repository, RecoveryReport) {
        let store = LocalDirStore::open(&dir.0).unwrap();
        Repository::open(Arc::new(store)).unwrap()
    }

    /// Where a conformance test's repository lives: a fresh directory, or a fresh bucket (under a prefix)
    /// on the test process's moto server.
    enum Fixture {
        Local(TempDir),
        S3(crate::store::s3::S3Config),
    }

    impl Fixture {
        fn local(name: &str) -> Fixture {
            Fixture::Local(TempDir::new(name))
        }

        /// Fails the test, saying how to install moto, when moto is missing: the S3 tests never skip.
        fn s3(name: &str) -> Fixture {
            let moto = crate::store::moto::Moto::shared().unwrap_or_else(|e| panic!("{e}"));
            Fixture::S3(moto.new_bucket(name, "gazeskin/test").unwrap_or_else(|e| panic!("{e}")))
        }

        /// A new store on the fixture's place (each call: another process would open its own).
        fn store(&self) -> Arc<dyn ObjectStore> {
            match self {
                Fixture::Local(dir) => Arc::new(LocalDirStore::open(&dir.0).unwrap()),
                Fixture::S3(config) => Arc::new(crate::store::s3::S3Store::open(config).unwrap()),
            }
        }

        fn open(&self) -> (Repository, RecoveryReport) {
            Repository::open(self.store()).unwrap()
        }

        fn shared(&self) -> bool {
            self.store().is_shared()
        }

        /// The keys under `dir/`, without `dir/`, sorted.
        fn names(&self, dir: &str) -> Vec<String> {
            let prefix = format!("{dir}/");
            self.store().list(&prefix).unwrap().iter().map(|k| k.as_str()[prefix.len()..].to_owned()).collect()
        }
    }

    /// Files under `dir/sub`, sorted, temporary files included.
    fn files_in(dir: &TempDir, sub: &str) -> Vec<String> {
        let mut names: Vec<String> = match fs::read_dir(dir.0.join(sub)) {
            Ok(entries) => entries.map(|e| e.unwrap().file_name().into_string().unwrap()).collect(),
            Err(_) => Vec::new(),
        };
        names.sort();
        names
    }

    /// Compressible bytes: 4096 bytes (well over the 1024-byte threshold) of a short repeating text.
    fn compressible() -> Vec<u8> {
        b"gaze drives the eyelids; ".iter().copied().cycle().take(4096).collect()
    }

    /// Incompressible bytes: a SHA-256 chain, which no coder shrinks by 10 %.
    fn incompressible(n: usize) -> Vec<u8> {
        let mut out = Vec::with_capacity(n);
        let mut block = Sha256::digest(b"seed");
        while out.len() < n {
            out.extend_from_slice(&block);
            block = Sha256::digest(block);
        }
        out.truncate(n);
        out
    }

    fn subject(repo: &Repository, id: &str, created_unix_ms: u64, content: &[u8]) -> SubjectRecord {
        let blob = repo.put_blob(content, "application/octet-stream").unwrap();
        SubjectRecord {
            id: id.into(),
            name: format!("subject {id}"),
            created_unix_ms,
            artifacts: vec![ArtifactRef { name: "model.bin".into(), blob }],
            meta: serde_json::json!({ "note": "test" }),
        }
    }

    fn job(id: &str, state: JobState) -> JobRecord {
        JobRecord {
            id: id.into(),
            kind: "fit".into(),
            subject_id: None,
            state,
            stage: "fitting".into(),
            fraction: 0.5,
            error: None,
            created_unix_ms: 1,
            updated_unix_ms: 1,
        }
    }

    /// Asserts that `result` failed with `kind` and a message containing `fragment`.
    fn check_err<T: fmt::Debug>(result: Result<T, StorageError>, kind: StorageErrorKind, fragment: &str) {
        let err = result.expect_err("expected an error");
        assert_eq!(err.kind, kind, "{err}");
        assert!(err.message.contains(fragment), "message {:?} lacks {fragment:?}", err.message);
        assert!(!err.message.ends_with('.'), "message ends with a period: {:?}", err.message);
    }

    fn blob_round_trip_and_same_bytes_twice_is_one_file(fx: &Fixture) {
        let (repo, _) = fx.open();
        let bytes = incompressible(3000);
        let a = repo.put_blob(&bytes, "application/octet-stream").unwrap();
        let b = repo.put_blob(&bytes, "application/octet-stream").unwrap();
        assert_eq!(a, b);
        assert_eq!(a.hash, hex::encode(Sha256::digest(&bytes)));
        assert_eq!(a.hash.len(), 64, "sha-256 is 32 bytes, 64 hex digits");
        assert_eq!(a.bytes, 3000);
        assert_eq!(a.encodings, Vec::<Encoding>::new(), "random bytes do not compress by 10 %");
        assert_eq!(repo.blob(&a.hash, Encoding::Identity).unwrap().unwrap(), bytes);
        assert_eq!(repo.blob_len(&a.hash, Encoding::Identity).unwrap(), Some(3000));
        assert_eq!(repo.blob(&a.hash, Encoding::Gzip).unwrap(), None);
        assert_eq!(fx.names("blobs"), vec![a.hash.clone()]);
        assert_eq!(a.etag(Encoding::Identity), format!("\"{}\"", a.hash));
    }

    fn a_put_asked_to_stop_stores_nothing_and_says_cancelled(fx: &Fixture) {
        let (repo, _) = fx.open();
        let bytes = compressible();
        // Stops on the second check: one piece of the compression runs, the next check stops it.
        let checks = std::cell::Cell::new(0);
        let stop = || {
            checks.set(checks.get() + 1);
            checks.get() > 1
        };
        let e = repo.put_blob_or_stop(&bytes, "application/json", &stop).unwrap_err();
        assert_eq!(e.kind, StorageErrorKind::Cancelled, "{e}");
        let hash = hex::encode(Sha256::digest(&bytes));
        for encoding in [Encoding::Identity, Encoding::Gzip, Encoding::Brotli] {
            assert_eq!(repo.blob_len(&hash, encoding).unwrap(), None, "{encoding:?} was stored");
        }
    }

    fn compressed_variants_decode_to_the_original(fx: &Fixture) {
        let (repo, _) = fx.open();
        let bytes = compressible();
        let blob = repo.put_blob(&bytes, "application/json").unwrap();
        assert_eq!(blob.encodings, vec![Encoding::Brotli, Encoding::Gzip]);

        let gz = repo.blob(&blob.hash, Encoding::Gzip).unwrap().unwrap();
        let mut decoded = Vec::new();
        flate2::read::GzDecoder::new(&gz[..]).read_to_end(&mut decoded).unwrap();
        assert_eq!(decoded, bytes);

        let br = repo.blob(&blob.hash, Encoding::Brotli).unwrap().unwrap();
        let mut decoded = Vec::new();
        brotli::Decompressor::new(&br[..], 4096).read_to_end(&mut decoded).unwrap();
        assert_eq!(decoded, bytes);
        assert!(br.len() < bytes.len() / 10, "a 25-byte period repeated compresses far below 10 %");

        // Storing it again reports the same variants without writing.
        assert_eq!(repo.put_blob(&bytes, "application/json").unwrap(), blob);
        let mut expected = vec![blob.hash.clone(), format!("{}.br", blob.hash), format!("{}.gz", blob.hash)];
        expected.sort();
        assert_eq!(fx.names("blobs"), expected);
    }

    fn small_blob_has_no_variants(fx: &Fixture) {
        let (repo, _) = fx.open();
        // 1023 bytes: one below the threshold, and compressible, so only the size keeps variants away.
        let bytes = vec![b'a'; 1023];
        let blob = repo.put_blob(&bytes, "text/plain").unwrap();
        assert!(blob.encodings.is_empty());
        assert_eq!(fx.names("blobs"), vec![blob.hash]);
    }

    #[test]
    fn key_validation_rejects_traversal_and_odd_characters() {
        for ok in ["blobs/abc", "subjects/s-1.json", "a_b/c-d.e"] {
            assert_eq!(Key::new(ok).unwrap().as_str(), ok);
        }
        check_err(Key::new("../x"), StorageErrorKind::InvalidKey, "segment '..' begins with '.'");
        check_err(Key::new("/abs"), StorageErrorKind::InvalidKey, "empty segment");
        check_err(Key::new("a//b"), StorageErrorKind::InvalidKey, "empty segment");
        check_err(Key::new("a/"), StorageErrorKind::InvalidKey, "empty segment");
        check_err(Key::new("a/./b"), StorageErrorKind::InvalidKey, "segment '.' begins with '.'");
        check_err(Key::new("blobs/.x.tmp-1"), StorageErrorKind::InvalidKey, "begins with '.'");
        check_err(Key::new("A"), StorageErrorKind::InvalidKey, "character 'A' is not allowed");
        check_err(Key::new("a\\b"), StorageErrorKind::InvalidKey, "character '\\\\' is not allowed");
        check_err(Key::new(""), StorageErrorKind::InvalidKey, "it is empty");
        // 200 bytes is the limit; 201 is one over.
        assert!(Key::new(&"a".repeat(200)).is_ok());
        check_err(Key::new(&"a".repeat(201)), StorageErrorKind::InvalidKey, "it is 201 bytes long");
    }

    #[test]
    fn id_validation() {
        for ok in ["s-0123456789abcdef", "a", "0-", &"a".repeat(64)] {
            validate_id(ok).unwrap();
        }
        check_err(validate_id(""), StorageErrorKind::InvalidId, "it is empty");
        check_err(validate_id("-a"), StorageErrorKind::InvalidId, "begins with '-'");
        check_err(validate_id("Ab"), StorageErrorKind::InvalidId, "character 'A' is not allowed");
        check_err(validate_id("../etc"), StorageErrorKind::InvalidId, "character '.' is not allowed");
        check_err(validate_id("a/b"), StorageErrorKind::InvalidId, "character '/' is not allowed");
        // 64 characters is the limit; 65 is one over.
        check_err(validate_id(&"a".repeat(65)), StorageErrorKind::InvalidId, "it is 65 bytes long");
        check_err(validate_id("x y"), StorageErrorKind::InvalidId, "ids are 1 to 64 characters");
    }

    fn blob_hash_is_validated_before_the_store_is_touched(fx: &Fixture) {
        let (repo, _) = fx.open();
        for bad in ["../../etc/passwd", "ABC", &"A".repeat(64), &"0".repeat(63), &"0".repeat(65)] {
            check_err(repo.blob(bad, Encoding::Identity), StorageErrorKind::InvalidKey, "64 lowercase hex digits");
            check_err(repo.blob_len(bad, Encoding::Gzip), StorageErrorKind::InvalidKey, "invalid blob hash");
        }
        assert_eq!(repo.blob(&"0".repeat(64), Encoding::Identity).unwrap(), None);
    }

    #[test]
    fn new_ids_are_valid_and_distinct() {
        let ids: BTreeSet<String> = (0..1000).map(|_| new_id("s-")).collect();
        assert_eq!(ids.len(), 1000, "a process-wide counter makes every id distinct");
        for id in &ids {
            validate_id(id).unwrap();
            assert_eq!(id.len(), 18, "'s-' and 16 hex digits");
        }
        validate_id(&new_id("-Bad Prefix!")).unwrap();
        validate_id(&new_id(&"j".repeat(100))).unwrap();
        validate_id(&new_id("")).unwrap();
    }

    /// A record naming `blob`, for the stage tests.
    fn record_of(id: &str, blob: BlobRef) -> SubjectRecord {
        SubjectRecord {
            id: id.into(),
            name: id.into(),
            created_unix_ms: 1,
            artifacts: vec![ArtifactRef { name: "model.bin".into(), blob }],
            meta: serde_json::Value::Null,
        }
    }

    fn an_uncommitted_stage_removes_its_blobs_and_only_those(fx: &Fixture) {
        let (repo, _) = fx.open();
        let kept = subject(&repo, "s-kept", 1, &compressible());
        repo.commit_subject(&kept).unwrap();
        let before = fx.names("blobs");
        {
            // A cancelled job: a new blob (with its variants) and one a committed subject already names.
            let mut stage = repo.stage();
            let mine = stage.put(&b"cancelled job's bytes ".repeat(100), "text/plain").unwrap();
            assert!(!mine.encodings.is_empty());
            stage.put(&compressible(), "application/octet-stream").unwrap();
            assert!(fx.names("blobs").len() > before.len());
        }
        let after_drop = fx.names("blobs");
        if fx.shared() {
            // Another replica's job may hold the same bytes: a shared store deletes nothing uncommitted.
            assert!(after_drop.len() > before.len() && before.iter().all(|b| after_drop.contains(b)));
        } else {
            assert_eq!(after_drop, before, "the committed subject's blob stays, the job's are gone");
        }
        assert_eq!(repo.blob(&kept.artifacts[0].blob.hash, Encoding::Identity).unwrap().unwrap(), compressible());

        // A failed commit (here an injected fault right before the record write) leaves nothing either.
        let faulty = repo.clone().with_fault(FaultPoint::AfterBlobsBeforeMetadata, FaultAction::Error);
        let mut stage = faulty.stage();
        let blob = stage.put(&incompressible(3000), "application/octet-stream").unwrap();
        check_err(stage.commit_subject(&record_of("s-failed", blob)), StorageErrorKind::Injected, "injected");
        if fx.shared() {
            assert!(fx.names("blobs").len() > after_drop.len(), "the failed commit's blob stays too");
        } else {
            assert_eq!(fx.names("blobs"), before);
        }
        assert_eq!(faulty.subject("s-failed").unwrap(), None);
    }

    fn a_record_is_created_once_and_a_second_commit_of_its_id_replaces_nothing(fx: &Fixture) {
        let (repo, _) = fx.open();
        let first = subject(&repo, "s-once", 1, &compressible());
        repo.commit_subject(&first).unwrap();
        let second = subject(&repo, "s-once", 2, &incompressible(1500));
        check_err(repo.commit_subject(&second), StorageErrorKind::Exists, "choose another id");
        assert_eq!(repo.subject("s-once").unwrap().as_ref(), Some(&first));
        // The loser's blobs were never named by a record: the next start removes them (on a store this
        // process owns; a shared store leaves them).
        drop(repo);
        let (repo, report) = fx.open();
        assert_eq!(report.orphan_blobs_removed, if fx.shared() { 0 } else { 1 });
        assert_eq!(repo.subject("s-once").unwrap().as_ref(), Some(&first));
    }

    fn a_blob_two_stages_hold_survives_the_one_that_gives_up(fx: &Fixture) {
        let (repo, _) = fx.open();
        let bytes = incompressible(2000);
        let mut winner = repo.stage();
        let mut loser = repo.stage();
        let blob = winner.put(&bytes, "application/octet-stream").unwrap();
        assert_eq!(loser.put(&bytes, "application/octet-stream").unwrap(), blob);
        drop(loser);
        assert_eq!(repo.blob_len(&blob.hash, Encoding::Identity).unwrap(), Some(2000), "still held by the winner");
        let r = record_of("t-won", blob.clone());
        let meta = TargetMeta { subject_id: "s".into(), n_vertices: 3, report: Default::default(), textures: vec![] };
        let target = TargetRecord { id: r.id, name: r.name, created_unix_ms: 1, artifacts: r.artifacts, meta };
        winner.commit_target(&target).unwrap();
        assert_eq!(repo.target("t-won").unwrap().as_ref(), Some(&target), "reads back typed");
        assert_eq!(repo.blob_len(&blob.hash, Encoding::Identity).unwrap(), Some(2000), "named by the target");
        assert!(repo.staged_map().is_empty());
        // And the next start's sweep agrees that nothing is orphaned.
        drop(repo);
        let (_, report) = fx.open();
        assert_eq!(report.orphan_blobs_removed, 0);
    }

    fn crash_between_blobs_and_metadata_keeps_the_old_state(fx: &Fixture) {
        let (repo, _) = fx.open();
        let old = subject(&repo, "s-old", 1, &compressible());
        repo.commit_subject(&old).unwrap();

        let repo = repo.with_fault(FaultPoint::AfterBlobsBeforeMetadata, FaultAction::Error);
        let new = subject(&repo, "s-new", 2, &incompressible(2000));
        check_err(repo.commit_subject(&new), StorageErrorKind::Injected, "injected fault");
        assert!(repo.blob_len(&new.artifacts[0].blob.hash, Encoding::Identity).unwrap().is_some());
        drop(repo);

        let (repo, report) = fx.open();
        assert_eq!(report.subjects, 1);
        assert_eq!(report.orphan_blobs_removed, if fx.shared() { 0 } else { 1 }, "the new subject's one blob");
        assert!(report.corrupt_records.is_empty());
        assert_eq!(repo.subjects().unwrap(), vec![old.clone()]);
        assert_eq!(repo.subject("s-new").unwrap(), None);
        let orphan = repo.blob_len(&new.artifacts[0].blob.hash, Encoding::Identity).unwrap();
        assert_eq!(orphan, if fx.shared() { Some(2000) } else { None });
        let old_blob = &old.artifacts[0].blob;
        assert_eq!(repo.blob(&old_blob.hash, Encoding::Identity).unwrap().unwrap(), compressible());
        for &encoding in &old_blob.encodings {
            assert!(repo.blob_len(&old_blob.hash, encoding).unwrap().is_some(), "{encoding:?}");
        }

        // A second restart has nothing left to repair.
        let (_, report) = fx.open();
        assert_eq!(report, RecoveryReport { subjects: 1, ..RecoveryReport::default() });
    }

    #[test]
    fn leftover_temp_file_is_removed_on_open_and_never_listed() {
        let dir = TempDir::new("temp");
        let (repo, _) = open(&dir);
        let blob = repo.put_blob(b"abc", "text/plain").unwrap();
        drop(repo);
        // What a crash inside write_atomic leaves: a hidden, half-written temporary file.
        let temp = format!(".{}.tmp-123", "f".repeat(64));
        fs::write(dir.0.join("blobs").join(&temp), b"half").unwrap();
        fs::create_dir_all(dir.0.join("subjects")).unwrap();
        fs::write(dir.0.join("subjects").join(".s-1.json.tmp-9"), b"{").unwrap();

        let store = LocalDirStore::open(&dir.0).unwrap();
        assert_eq!(files_in(&dir, "blobs"), vec![blob.hash.clone()]);
        assert!(files_in(&dir, "subjects").is_empty());

        // Even one that appears later (a write in flight) is not a key.
        fs::write(dir.0.join("blobs").join(&temp), b"half").unwrap();
        let listed: Vec<String> = store.list("blobs/").unwrap().iter().map(|k| k.as_str().to_owned()).collect();
        assert_eq!(listed, vec![format!("blobs/{}", blob.hash)]);
    }

    fn interrupted_jobs_fail_on_restart(fx: &Fixture) {
        let (repo, _) = fx.open();
        repo.put_job(&job("j-running", JobState::Running)).unwrap();
        repo.put_job(&job("j-queued", JobState::Queued)).unwrap();
        let done = JobRecord { fraction: 1.0, ..job("j-done", JobState::Succeeded) };
        repo.put_job(&done).unwrap();
        drop(repo);

        let (repo, report) = fx.open();
        if fx.shared() {
            // They may be running on another replica: a shared store's open leaves every job as it is.
            assert!(report.interrupted_jobs.is_empty());
            assert_eq!(repo.job("j-running").unwrap().unwrap(), job("j-running", JobState::Running));
            assert_eq!(repo.job("j-done").unwrap().unwrap(), done);
            return;
        }
        let mut interrupted = report.interrupted_jobs.clone();
        interrupted.sort();
        assert_eq!(interrupted, vec!["j-queued".to_owned(), "j-running".to_owned()]);
        for id in ["j-running", "j-queued"] {
            let j = repo.job(id).unwrap().unwrap();
            assert_eq!(j.state, JobState::Failed);
            assert_eq!(j.error.as_deref(), Some("interrupted by a server restart; submit it again"));
            assert!(j.updated_unix_ms > 1, "updated to the restart time");
        }
        assert_eq!(repo.job("j-done").unwrap().unwrap(), done);
        assert_eq!(repo.jobs().unwrap().len(), 3);

        // The rewrite was durable: the next restart finds nothing to interrupt.
        let (_, report) = fx.open();
        assert!(report.interrupted_jobs.is_empty());
    }

    fn job_fault_fails_before_writing(fx: &Fixture) {
        let (repo, _) = fx.open();
        repo.put_job(&job("j-1", JobState::Running)).unwrap();
        let repo = repo.with_fault(FaultPoint::BeforeJobUpdate, FaultAction::Error);
        check_err(repo.put_job(&job("j-1", JobState::Succeeded)), StorageErrorKind::Injected, "injected fault");
        assert_eq!(repo.job("j-1").unwrap().unwrap().state, JobState::Running);
        check_err(repo.put_job(&job("J", JobState::Queued)), StorageErrorKind::InvalidId, "invalid id 'J'");
    }

    fn corrupt_subject_is_reported_and_skipped(fx: &Fixture) {
        let (repo, _) = fx.open();
        let good = subject(&repo, "s-good", 1, b"good");
        repo.commit_subject(&good).unwrap();
        // A blob no readable subject names: it may belong to the corrupt one, so it must survive.
        let maybe_theirs = repo.put_blob(b"theirs", "text/plain").unwrap();
        drop(repo);
        let garbage: &[u8] = b"\x00\xff not json {";
        let store = fx.store();
        let bad_key = Key::new("subjects/s-bad.json").unwrap();
        store.put(&bad_key, garbage).unwrap();
        // Valid JSON under the wrong name is corrupt too.
        let mut other = good.clone();
        other.id = "s-other".into();
        store.put(&Key::new("subjects/s-wrong.json").unwrap(), &serde_json::to_vec(&other).unwrap()).unwrap();

        let (repo, report) = fx.open();
        assert_eq!(report.subjects, 1);
        assert_eq!(report.corrupt_records, vec!["subjects/s-bad.json".to_owned(), "subjects/s-wrong.json".to_owned()]);
        assert_eq!(report.orphan_blobs_removed, 0);
        assert!(repo.blob_len(&maybe_theirs.hash, Encoding::Identity).unwrap().is_some());
        assert_eq!(repo.subjects().unwrap(), vec![good]);
        check_err(repo.subject("s-bad"), StorageErrorKind::Corrupt, "corrupt record subjects/s-bad.json");
        assert_eq!(store.get(&bad_key).unwrap().unwrap(), garbage, "never deleted");
    }

    fn commit_with_missing_blob_writes_nothing(fx: &Fixture) {
        let (repo, _) = fx.open();
        let mut record = subject(&repo, "s-1", 1, b"present");
        record.artifacts.push(ArtifactRef {
            name: "texture.png".into(),
            blob: BlobRef { hash: "0".repeat(64), bytes: 10, media_type: "image/png".into(), encodings: Vec::new() },
        });
        check_err(repo.commit_subject(&record), StorageErrorKind::MissingBlob, "texture.png");
        assert!(fx.names("subjects").is_empty());
        assert_eq!(repo.subject("s-1").unwrap(), None);

        record.artifacts.pop();
        record.artifacts[0].blob.encodings.push(Encoding::Gzip);
        check_err(repo.commit_subject(&record), StorageErrorKind::MissingBlob, ".gz that is not stored");
        record.artifacts[0].blob.encodings.clear();
        record.artifacts[0].blob.bytes += 1;
        check_err(repo.commit_subject(&record), StorageErrorKind::Corrupt, "the store holds 7");
        record.artifacts[0].blob.bytes -= 1;
        record.id = "S/1".into();
        check_err(repo.commit_subject(&record), StorageErrorKind::InvalidId, "invalid id");
        assert!(fx.names("subjects").is_empty());
    }

    fn subjects_are_sorted_by_creation_then_id(fx: &Fixture) {
        let (repo, _) = fx.open();
        for (id, created) in [("s-c", 5), ("s-b", 1), ("s-a", 5)] {
            repo.commit_subject(&subject(&repo, id, created, id.as_bytes())).unwrap();
        }
        let ids: Vec<String> = repo.subjects().unwrap().into_iter().map(|s| s.id).collect();
        assert_eq!(ids, vec!["s-b", "s-a", "s-c"]);
    }

    fn store_list_delete_and_prefix_checks(fx: &Fixture) {
        let store = fx.store();
        let k = |s: &str| Key::new(s).unwrap();
        assert!(store.put_if_absent(&k("a/b/c"), b"1").unwrap());
        assert!(!store.put_if_absent(&k("a/b/c"), b"2").unwrap());
        assert_eq!(store.get(&k("a/b/c")).unwrap().unwrap(), b"1");
        store.put(&k("a/b/c"), b"22").unwrap();
        assert_eq!(store.len(&k("a/b/c")).unwrap(), Some(2));
        store.put(&k("a/d"), b"").unwrap();
        let all: Vec<String> = store.list("").unwrap().into_iter().map(|k| k.0).collect();
        assert_eq!(all, vec!["a/b/c", "a/d"]);
        let some: Vec<String> = store.list("a/b").unwrap().into_iter().map(|k| k.0).collect();
        assert_eq!(some, vec!["a/b/c"]);
        assert!(store.list("nothing/").unwrap().is_empty());
        check_err(store.list("../"), StorageErrorKind::InvalidKey, "invalid key '..'");
        store.delete(&k("a/b/c")).unwrap();
        store.delete(&k("a/b/c")).unwrap();
        assert_eq!(store.get(&k("a/b/c")).unwrap(), None);
        assert_eq!(store.len(&k("a/b")).unwrap(), None, "a directory is not an object");
    }

    /// Two stores on one place (two replicas on one bucket) creating one key at the same moment: exactly
    /// one create succeeds, and the object holds its bytes.
    fn two_stores_racing_on_one_key_create_it_once(fx: &Fixture) {
        let stores = [fx.store(), fx.store()];
        let key = Key::new("subjects/s-raced.json").unwrap();
        // 8 writers, 4 per store: enough to overlap on 2 cores and against moto's threads.
        let wins: Vec<(usize, bool)> = std::thread::scope(|scope| {
            let handles: Vec<_> = (0..8)
                .map(|i| {
                    let (store, key) = (&stores[i % 2], &key);
                    scope.spawn(move || (i, store.put_if_absent(key, format!("writer {i}").as_bytes()).unwrap()))
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        let winners: Vec<usize> = wins.iter().filter(|(_, won)| *won).map(|(i, _)| *i).collect();
        assert_eq!(winners.len(), 1, "{wins:?}");
        let stored = stores[1].get(&key).unwrap().unwrap();
        assert_eq!(stored, format!("writer {}", winners[0]).as_bytes());
    }

    /// On a shared store a started job claims its product: a second job for it is refused (and its record and
    /// lease removed) while the first is live, and allowed once the first has ended. One process's store
    /// needs no claim (the job manager reserves ids in memory).
    fn a_started_job_claims_its_product_on_a_shared_store(fx: &Fixture) {
        let (repo, _) = fx.open();
        let for_subject = |id: &str, state| JobRecord {
            kind: "build_subject".into(),
            subject_id: Some("s-x".into()),
            updated_unix_ms: now_unix_ms(),
            ..job(id, state)
        };
        // What `JobManager::start` does: the first record, then the claim.
        let start = |repo: &Repository, id: &str| {
            let record = for_subject(id, JobState::Queued);
            repo.put_job(&record).and_then(|()| repo.claim(&record))
        };
        start(&repo, "j-1").unwrap();
        let second = start(&repo, "j-2");
        if fx.shared() {
            check_err(second, StorageErrorKind::Exists, "subject \"s-x\" is being made by job j-1");
            assert_eq!(repo.job("j-2").unwrap(), None, "the refused job's record is removed");
            assert_eq!(fx.store().get(&Key::new("leases/j-2").unwrap()).unwrap(), None, "and its lease");
        } else {
            second.unwrap();
        }
        // A stage boundary is not a new claim; the end of the job frees the id.
        repo.put_job(&for_subject("j-1", JobState::Running)).unwrap();
        repo.put_job(&JobRecord { error: Some("failed".into()), ..for_subject("j-1", JobState::Failed) }).unwrap();
        start(&repo, "j-3").unwrap();
        if fx.shared() {
            // A claim whose job's replica died (it stopped renewing the lease) is taken over, and the job
            // reads as failed everywhere. The repository that held it is dropped first: its renewals stop.
            repo.put_job(&for_subject("j-3", JobState::Running)).unwrap();
            assert_eq!(repo.job("j-3").unwrap().unwrap().state, JobState::Running, "its lease is fresh");
            drop(repo);
            let (repo, _) = fx.open();
            assert_eq!(repo.job("j-3").unwrap().unwrap().state, JobState::Running, "read by another replica");
            fx.store().put(&Key::new("leases/j-3").unwrap(), b"1").unwrap();
            let stopped = repo.job("j-3").unwrap().unwrap();
            assert_eq!((stopped.state, stopped.error.as_deref()), (JobState::Failed, Some(lease::STOPPED_MESSAGE)));
            assert_eq!(repo.jobs().unwrap().iter().find(|j| j.id == "j-3"), Some(&stopped));
            start(&repo, "j-4").unwrap();
            check_err(start(&repo, "j-5"), StorageErrorKind::Exists, "job j-4");
            // A finished job's lease is gone.
            repo.put_job(&for_subject("j-4", JobState::Succeeded)).unwrap();
            assert_eq!(fx.store().get(&Key::new("leases/j-4").unwrap()).unwrap(), None);
        }
    }

    /// A cancel request from another replica (a `DELETE` where the job does not run) stands until the job's
    /// final record removes it; one for a job that has ended or does not exist leaves nothing behind. On a
    /// store one process owns there is no other replica to ask.
    fn a_cancel_request_stands_until_the_job_ends(fx: &Fixture) {
        let (owner, _) = fx.open();
        let (other, _) = fx.open();
        owner.put_job(&job("j-1", JobState::Running)).unwrap();
        assert!(!owner.cancel_requested("j-1").unwrap());
        let requested = other.request_cancel("j-1").unwrap();
        if !fx.shared() {
            assert!(!requested);
            assert!(!owner.cancel_requested("j-1").unwrap());
            return;
        }
        assert!(requested);
        assert!(owner.cancel_requested("j-1").unwrap(), "the running replica sees the request");
        owner.put_job(&job("j-1", JobState::Cancelled)).unwrap();
        assert!(!owner.cancel_requested("j-1").unwrap(), "the final record removes the request");
        assert!(!other.request_cancel("j-1").unwrap(), "an ended job takes no request");
        assert!(!other.request_cancel("j-none").unwrap(), "nor does one that does not exist");
        assert!(fx.names("cancels").is_empty(), "{:?}", fx.names("cancels"));
        check_err(other.request_cancel("J/1"), StorageErrorKind::InvalidId, "invalid id");
    }

    /// The sweep of a shared store ([`sweep`]) removes blobs that no record names once they are past the grace
    /// period, never while a job is live on any replica or another sweep runs, and a job waits while one
    /// runs. A store one process owns is swept by its open instead.
    fn the_sweep_removes_old_orphans_only_while_no_job_runs(fx: &Fixture) {
        use std::time::Duration;
        use sweep::SweepReport;
        let (repo, _) = fx.open();
        if !fx.shared() {
            let report = repo.sweep_shared(Duration::ZERO).unwrap();
            assert!(report.skipped.as_deref().is_some_and(|why| why.contains("not shared")), "{report:?}");
            assert!(!repo.sweep_running().unwrap());
            return;
        }
        let named = subject(&repo, "s-1", 1, b"named");
        repo.commit_subject(&named).unwrap();
        let orphan = repo.put_blob(&compressible(), "text/plain").unwrap();
        assert_eq!(orphan.encodings.len(), 2, "an orphan with both variants");
        let present = |b: &BlobRef| repo.blob_len(&b.hash, Encoding::Identity).unwrap().is_some();

        // Younger than the grace period: kept.
        let report = repo.sweep_shared(sweep::GRACE).unwrap();
        assert_eq!(report, SweepReport { removed: 0, kept_young: 1, skipped: None });
        assert!(present(&orphan));

        // A job live on another replica: no sweep at all (it may be about to name the orphan).
        let (other, _) = fx.open();
        other.put_job(&job("j-live", JobState::Running)).unwrap();
        let report = repo.sweep_shared(Duration::ZERO).unwrap();
        assert!(report.skipped.as_deref().is_some_and(|why| why.contains("jobs are running: j-live")), "{report:?}");
        assert!(present(&orphan));
        other.put_job(&job("j-live", JobState::Succeeded)).unwrap();

        // Another replica sweeping: no second sweep, and a job waits until it ends.
        let sweep_key = Key::new("sweep").unwrap();
        fx.store().put(&sweep_key, format!("{} someone", now_unix_ms() + 60_000).as_bytes()).unwrap();
        assert!(repo.sweep_running().unwrap());
        let report = repo.sweep_shared(Duration::ZERO).unwrap();
        assert_eq!(report.skipped.as_deref(), Some("another replica is sweeping"));
        std::thread::scope(|scope| {
            let waiter = scope.spawn(|| other.wait_while_swept(&|| false));
            // Over one look at the sweep's lease (every 250 ms).
            std::thread::sleep(Duration::from_millis(600));
            assert!(!waiter.is_finished(), "a job went on while a sweep ran");
            fx.store().delete(&sweep_key).unwrap();
            waiter.join().unwrap().unwrap();
        });
        assert!(present(&orphan));

        // A sweeper that died (its lease ran out) is taken over; past the grace period (zero here) the
        // orphan goes with its variants, what a record names stays, and the sweep's lease is removed.
        fx.store().put(&sweep_key, b"1 dead").unwrap();
        assert!(!repo.sweep_running().unwrap());
        let report = repo.sweep_shared(Duration::ZERO).unwrap();
        assert_eq!(report, SweepReport { removed: 1, kept_young: 0, skipped: None });
        for encoding in [Encoding::Identity, Encoding::Brotli, Encoding::Gzip] {
            assert_eq!(repo.blob_len(&orphan.hash, encoding).unwrap(), None, "{encoding:?}");
        }
        assert!(present(&named.artifacts[0].blob));
        assert_eq!(fx.store().get(&sweep_key).unwrap(), None);
    }

    /// Runs each conformance test above on both backends: `store::tests::local::NAME` on a fresh
    /// directory, `store::tests::s3::NAME` on a fresh bucket of the test process's moto server.
    macro_rules! on_both_backends {
        ($($name:ident),* $(,)?) => {
            mod local {
                $(#[test] fn $name() { super::$name(&super::Fixture::local(stringify!($name))) })*
            }
            mod s3 {
                $(#[test] fn $name() { super::$name(&super::Fixture::s3(stringify!($name))) })*
            }
        };
    }

    on_both_backends!(
        blob_round_trip_and_same_bytes_twice_is_one_file,
        a_put_asked_to_stop_stores_nothing_and_says_cancelled,
        compressed_variants_decode_to_the_original,
        small_blob_has_no_variants,
        blob_hash_is_validated_before_the_store_is_touched,
        an_uncommitted_stage_removes_its_blobs_and_only_those,
        a_record_is_created_once_and_a_second_commit_of_its_id_replaces_nothing,
        a_blob_two_stages_hold_survives_the_one_that_gives_up,
        crash_between_blobs_and_metadata_keeps_the_old_state,
        interrupted_jobs_fail_on_restart,
        job_fault_fails_before_writing,
        corrupt_subject_is_reported_and_skipped,
        commit_with_missing_blob_writes_nothing,
        subjects_are_sorted_by_creation_then_id,
        store_list_delete_and_prefix_checks,
        two_stores_racing_on_one_key_create_it_once,
        a_started_job_claims_its_product_on_a_shared_store,
        a_cancel_request_stands_until_the_job_ends,
        the_sweep_removes_old_orphans_only_while_no_job_runs,
    );

    #[test]
    fn fault_env_values_parse() {
        assert_eq!(parse_fault("after-blobs-abort"), Some((FaultPoint::AfterBlobsBeforeMetadata, FaultAction::Abort)));
        assert_eq!(parse_fault("after-blobs-error"), Some((FaultPoint::AfterBlobsBeforeMetadata, FaultAction::Error)));
        assert_eq!(parse_fault("before-job-update-abort"), Some((FaultPoint::BeforeJobUpdate, FaultAction::Abort)));
        for other in ["", "1", "AFTER-BLOBS-ABORT", "after-blobs-abort ", "before-job-update-error"] {
            assert_eq!(parse_fault(other), None, "{other:?}");
        }
    }

    #[test]
    fn serde_names_are_snake_case() {
        assert_eq!(serde_json::to_string(&JobState::Cancelled).unwrap(), "\"cancelled\"");
        assert_eq!(serde_json::to_string(&Encoding::Brotli).unwrap(), "\"brotli\"");
        assert!(JobState::Failed.is_terminal() && !JobState::Running.is_terminal() && !JobState::Queued.is_terminal());
        assert_eq!((Encoding::Gzip.suffix(), Encoding::Gzip.header_value()), (".gz", Some("gzip")));
        assert_eq!((Encoding::Brotli.suffix(), Encoding::Brotli.header_value()), (".br", Some("br")));
        assert_eq!((Encoding::Identity.suffix(), Encoding::Identity.header_value()), ("", None));
    }
}
