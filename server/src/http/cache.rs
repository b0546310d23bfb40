//! In-memory caches of what the server serves most: committed subject records and artifact bytes.
//!
//! Both are safe to cache without invalidation: a committed subject is never rewritten (ids are unique and
//! uploads to an existing id are refused) and blobs are immutable by construction (content-addressed).

use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex, RwLock};

use bytes::Bytes;

use crate::store::{ArtifactRef, BlobRef, Encoding, Repository, SubjectRecord, TargetRecord};

use super::blocking;
use super::error::AppError;

/// Subject records and blob bytes, shared by all handlers.
#[derive(Debug)]
pub struct Cache {
    repo: Arc<Repository>,
    subjects: RwLock<HashMap<String, Arc<SubjectRecord>>>,
    targets: RwLock<HashMap<String, Arc<TargetRecord>>>,
    /// Blobs by hash, from every cached subject (for the content-addressed artifact route).
    by_hash: RwLock<HashMap<(String, String), BlobRef>>,
    blobs: Mutex<BlobCache>,
}

/// A record whose artifacts the cache indexes by hash.
trait CachedRecord {
    fn id(&self) -> &str;
    fn artifacts(&self) -> &[ArtifactRef];
}

impl CachedRecord for SubjectRecord {
    fn id(&self) -> &str {
        &self.id
    }
    fn artifacts(&self) -> &[ArtifactRef] {
        &self.artifacts
    }
}

impl CachedRecord for TargetRecord {
    fn id(&self) -> &str {
        &self.id
    }
    fn artifacts(&self) -> &[ArtifactRef] {
        &self.artifacts
    }
}

#[derive(Debug)]
struct BlobCache {
    map: HashMap<(String, Encoding), Bytes>,
    order: VecDeque<(String, Encoding)>,
    bytes: usize,
    budget: usize,
}

fn read<T>(l: &RwLock<T>) -> std::sync::RwLockReadGuard<'_, T> {
    l.read().unwrap_or_else(|p| p.into_inner())
}

fn write<T>(l: &RwLock<T>) -> std::sync::RwLockWriteGuard<'_, T> {
    l.write().unwrap_or_else(|p| p.into_inner())
}

impl Cache {
    /// An empty cache over `repo` keeping at most `blob_budget` bytes of blobs (oldest evicted first).
    pub fn new(repo: Arc<Repository>, blob_budget: usize) -> Cache {
        Cache {
            repo,
            subjects: RwLock::new(HashMap::new()),
            targets: RwLock::new(HashMap::new()),
            by_hash: RwLock::new(HashMap::new()),
            blobs: Mutex::new(BlobCache { map: HashMap::new(), order: VecDeque::new(), bytes: 0, budget: blob_budget }),
        }
    }

    fn remember_in<R: CachedRecord>(&self, map: &RwLock<HashMap<String, Arc<R>>>, record: R) -> Arc<R> {
        let mut by_hash = write(&self.by_hash);
        for a in record.artifacts() {
            by_hash.insert((a.blob.hash.clone(), a.name.clone()), a.blob.clone());
        }
        let record = Arc::new(record);
        write(map).insert(record.id().to_string(), record.clone());
        record
    }

    fn remember(&self, record: SubjectRecord) -> Arc<SubjectRecord> {
        self.remember_in(&self.subjects, record)
    }

    /// A committed target (id already validated), from memory or from storage.
    pub async fn target(&self, id: &str) -> Result<Option<Arc<TargetRecord>>, AppError> {
        if let Some(r) = read(&self.targets).get(id) {
            return Ok(Some(r.clone()));
        }
        let repo = self.repo.clone();
        let key = id.to_string();
        Ok(blocking(move || Ok(repo.target(&key)?)).await?.map(|r| self.remember_in(&self.targets, r)))
    }

    /// Every committed target.
    pub async fn targets(&self) -> Result<Vec<Arc<TargetRecord>>, AppError> {
        let repo = self.repo.clone();
        let all = blocking(move || Ok(repo.targets()?)).await?;
        Ok(all.into_iter().map(|r| self.remember_in(&self.targets, r)).collect())
    }

    /// A committed subject (id already validated), from memory or from storage.
    pub async fn subject(&self, id: &str) -> Result<Option<Arc<SubjectRecord>>, AppError> {
        if let Some(r) = read(&self.subjects).get(id) {
            return Ok(Some(r.clone()));
        }
        let repo = self.repo.clone();
        let key = id.to_string();
        Ok(blocking(move || Ok(repo.subject(&key)?)).await?.map(|r| self.remember(r)))
    }

    /// Every committed subject (read from storage, so uploads committed meanwhile appear).
    pub async fn subjects(&self) -> Result<Vec<Arc<SubjectRecord>>, AppError> {
        let repo = self.repo.clone();
        let all = blocking(move || Ok(repo.subjects()?)).await?;
        Ok(all.into_iter().map(|r| self.remember(r)).collect())
    }

    /// The blob stored under `hash` as artifact `name` of some subject.
    pub async fn artifact(&self, hash: &str, name: &str) -> Result<Option<BlobRef>, AppError> {
        let key = (hash.to_string(), name.to_string());
        if let Some(b) = read(&self.by_hash).get(&key) {
            return Ok(Some(b.clone()));
        }
        self.subjects().await?;
        self.targets().await?;
        Ok(read(&self.by_hash).get(&key).cloned())
    }

    /// The bytes of one representation of a blob.
    pub async fn blob(&self, blob: &BlobRef, enc: Encoding) -> Result<Bytes, AppError> {
        let key = (blob.hash.clone(), enc);
        if let Some(b) = self.blobs.lock().unwrap_or_else(|p| p.into_inner()).map.get(&key) {
            return Ok(b.clone());
        }
        let repo = self.repo.clone();
        let hash = blob.hash.clone();
        let bytes = blocking(move || Ok(repo.blob(&hash, enc)?)).await?.ok_or_else(|| {
            AppError::Internal(format!("blob {}{} is referenced but missing", blob.hash, enc.suffix()))
        })?;
        let bytes = Bytes::from(bytes);
        let mut cache = self.blobs.lock().unwrap_or_else(|p| p.into_inner());
        if bytes.len() <= cache.budget && !cache.map.contains_key(&key) {
            while cache.bytes + bytes.len() > cache.budget {
                let Some(old) = cache.order.pop_front() else { break };
                if let Some(b) = cache.map.remove(&old) {
                    cache.bytes -= b.len();
                }
            }
            cache.bytes += bytes.len();
            cache.order.push_back(key.clone());
            cache.map.insert(key, bytes.clone());
        }
        Ok(bytes)
    }
}
