//! Job leases on a shared store: how a replica tells the others that the jobs it runs are alive, so that a
//! job whose replica died reads as failed everywhere instead of running for ever.
//!
//! For each unfinished job it wrote, a process keeps `leases/<job id>` holding the time (milliseconds since
//! the Unix epoch, the holder's clock) until which the job counts as alive: [`lease_ttl`] ahead, renewed
//! every sixth of that by a thread of its own. The lease is written before the job's record and removed
//! after its final record, so a reader never sees a live record without its lease. A reader that finds an
//! unfinished record whose lease has run out reports the job failed with [`STOPPED_MESSAGE`]; the record
//! itself is not rewritten (if the holder was only cut off and comes back, its next write is the truth).
//! Replicas' clocks are assumed to agree to well within the lease (NTP does).

use std::collections::HashSet;
use std::sync::{Arc, Mutex, Weak};
use std::time::Duration;

use super::{JobRecord, JobState, Key, ObjectStore, StorageError, now_unix_ms};

/// What a job whose replica stopped renewing its lease reads as.
pub const STOPPED_MESSAGE: &str = "the server running it stopped; submit it again";
/// How long a lease lasts unless the test hook `GAZESKIN_LEASE_MS` says otherwise: a replica that dies is
/// seen dead within this time (plus one renewal); a live one renews every sixth of it.
const DEFAULT_TTL: Duration = Duration::from_secs(30);
/// Renewals per lease period: a few missed renewals (a slow store) do not expire a live job.
const RENEWALS_PER_TTL: u32 = 6;
const LEASES_PREFIX: &str = "leases/";

/// The lease period: `GAZESKIN_LEASE_MS` (a test hook, like `GAZESKIN_FAULT`: a crash test shortens it for
/// the replica it kills) or 30 seconds.
pub fn lease_ttl() -> Duration {
    std::env::var("GAZESKIN_LEASE_MS")
        .ok()
        .and_then(|v| v.parse::<u64>().ok())
        .filter(|&ms| ms >= 100)
        .map_or(DEFAULT_TTL, Duration::from_millis)
}

fn lease_key(job_id: &str) -> Result<Key, StorageError> {
    Key::new(&format!("{LEASES_PREFIX}{job_id}"))
}

/// The leases this process holds, renewed by a thread that ends once the repository is gone.
#[derive(Debug)]
pub(super) struct Leases {
    store: Arc<dyn ObjectStore>,
    ttl: Duration,
    held: Mutex<HashSet<String>>,
}

impl Leases {
    /// Starts holding leases on `store`, with a renewal thread.
    pub(super) fn start(store: Arc<dyn ObjectStore>) -> Arc<Leases> {
        let ttl = lease_ttl();
        let leases = Arc::new(Leases { store, ttl, held: Mutex::new(HashSet::new()) });
        let weak = Arc::downgrade(&leases);
        let spawned =
            std::thread::Builder::new().name("gazeskin-leases".into()).spawn(move || renew_until_dropped(&weak, ttl));
        if let Err(e) = spawned {
            tracing::error!(error = %e, "cannot start the lease renewal thread; other replicas will see this one's jobs as stopped");
        }
        leases
    }

    fn held(&self) -> std::sync::MutexGuard<'_, HashSet<String>> {
        // A plain set: a panic elsewhere while it was locked leaves it consistent.
        self.held.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Writes `job_id`'s lease now and keeps renewing it.
    pub(super) fn hold(&self, job_id: &str) -> Result<(), StorageError> {
        self.write(job_id)?;
        self.held().insert(job_id.to_owned());
        Ok(())
    }

    /// Stops renewing `job_id`'s lease and removes it (the job's final record is written).
    pub(super) fn release(&self, job_id: &str) {
        self.held().remove(job_id);
        if let Err(e) = lease_key(job_id).and_then(|key| self.store.delete(&key)) {
            tracing::warn!(error = %e, job = job_id, "cannot remove a finished job's lease");
        }
    }

    fn write(&self, job_id: &str) -> Result<(), StorageError> {
        let until = now_unix_ms().saturating_add(u64::try_from(self.ttl.as_millis()).unwrap_or(u64::MAX));
        self.store.put(&lease_key(job_id)?, until.to_string().as_bytes())
    }

    /// `job` as other replicas should see it: failed with [`STOPPED_MESSAGE`] when it is unfinished and
    /// its lease ran out (or never existed), else as recorded.
    pub(super) fn judge(store: &dyn ObjectStore, job: JobRecord) -> Result<JobRecord, StorageError> {
        if job.state.is_terminal() {
            return Ok(job);
        }
        let until = store.get(&lease_key(&job.id)?)?.as_deref().and_then(parse_until);
        match until {
            Some(until) if now_unix_ms() <= until => Ok(job),
            _ => Ok(JobRecord {
                state: JobState::Failed,
                error: Some(STOPPED_MESSAGE.to_owned()),
                updated_unix_ms: until.unwrap_or(job.updated_unix_ms).max(job.updated_unix_ms),
                ..job
            }),
        }
    }
}

/// The ids of the jobs whose leases are live now, on any replica (what a sweep of orphan blobs must not
/// run alongside: see [`super::sweep`]).
pub(super) fn live_jobs(store: &dyn ObjectStore) -> Result<Vec<String>, StorageError> {
    let now = now_unix_ms();
    let mut live = Vec::new();
    for key in store.list(LEASES_PREFIX)? {
        if store.get(&key)?.as_deref().and_then(parse_until).is_some_and(|until| now <= until) {
            live.push(key.as_str()[LEASES_PREFIX.len()..].to_owned());
        }
    }
    Ok(live)
}

/// A lease's content: until when the job counts as alive, in milliseconds since the Unix epoch.
fn parse_until(bytes: &[u8]) -> Option<u64> {
    std::str::from_utf8(bytes).ok()?.trim().parse().ok()
}

/// The renewal loop: every sixth of the lease period, rewrites the lease of every job still held.
fn renew_until_dropped(leases: &Weak<Leases>, ttl: Duration) {
    loop {
        std::thread::sleep(ttl / RENEWALS_PER_TTL);
        let Some(leases) = leases.upgrade() else { return };
        let held: Vec<String> = leases.held().iter().cloned().collect();
        for job_id in held {
            if let Err(e) = leases.write(&job_id) {
                tracing::warn!(error = %e, job = %job_id, "cannot renew a job's lease");
            }
        }
    }
}
