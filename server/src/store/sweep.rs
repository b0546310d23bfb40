//! The orphan sweep on a shared store: removing blobs that no record names while other replicas run, by
//! never running alongside a job.
//!
//! A blob that no record names is an orphan (its job failed, was cancelled, or its replica died), or one a
//! live job has just stored, or found stored already (content addressing: a job whose bytes match an
//! orphan's reuses it), and is about to name in its record. Age cannot tell these apart, since a job may
//! reuse an orphan a year old. So the sweep excludes jobs instead, through the leases of [`super::lease`]:
//!
//! - the sweeper writes `sweep` (its own lease: until when it counts as running, and a token), *then* lists
//!   `leases/` and gives up when any job's lease is live;
//! - a job writes its lease (with its first record), *then* waits while `sweep` is live
//!   ([`Repository::wait_while_swept`]) before it stores anything.
//!
//! The store's reads follow its writes (S3 and the compatible stores are strongly consistent), so at least
//! one of the two sees the other: no job stores or reuses a blob while a sweep deletes. Before each delete
//! the sweeper checks that `sweep` still holds its token and is live, renewing it, and stops otherwise. On
//! top of that, a blob is swept only when its newest object is older than [`GRACE`]: the margin for a
//! replica that stalled past its lease (a paused machine) and then commits what it stored. What this does
//! not cover: a sweeper that stalls for longer than its lease between its last check and a delete (the
//! store offers no delete conditional on another object, so no lease-based lock can rule that out).

use std::collections::BTreeSet;
use std::time::Duration;

use super::lease::{self, lease_ttl};
use super::{
    BLOBS_PREFIX, Encoding, Key, Repository, SUBJECTS_PREFIX, StorageError, SubjectRecord, TARGETS_PREFIX, blob_key,
    new_id, now_unix_ms, validate_hash,
};

/// Blobs younger than this are never swept: longer than any job's time from storing a blob to committing
/// its record, and than any stall of a replica that comes back to commit.
pub const GRACE: Duration = Duration::from_secs(3600);
/// How often a job waiting for a sweep to end looks at `sweep` again.
const WAIT_POLL: Duration = Duration::from_millis(250);
const SWEEP_KEY: &str = "sweep";

/// What [`Repository::sweep_shared`] did.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SweepReport {
    /// Blobs removed (a blob and its variants count once).
    pub removed: usize,
    /// Blobs no record names that were kept for being younger than the grace period.
    pub kept_young: usize,
    /// Why the sweep did not run, or stopped early; `None` when it went through.
    pub skipped: Option<String>,
}

impl SweepReport {
    fn skipped(why: impl Into<String>) -> SweepReport {
        SweepReport { skipped: Some(why.into()), ..SweepReport::default() }
    }
}

fn ms(d: Duration) -> u64 {
    u64::try_from(d.as_millis()).unwrap_or(u64::MAX)
}

/// The content of `sweep`: until when (ms since the epoch) and whose.
fn parse_sweep(bytes: &[u8]) -> Option<(u64, String)> {
    let text = std::str::from_utf8(bytes).ok()?;
    let (until, token) = text.trim().split_once(' ')?;
    Some((until.parse().ok()?, token.to_owned()))
}

/// Whether `sweep` holds a live sweep. One that cannot be read is not (a sweeper's write is atomic, so that
/// is a foreign object, and jobs must not wait on it for ever).
fn live(bytes: &[u8]) -> bool {
    parse_sweep(bytes).is_some_and(|(until, _)| now_unix_ms() <= until)
}

impl Repository {
    /// On a shared store, removes the blobs that no subject or target record names and that are older than
    /// `grace` (the server uses [`GRACE`]), unless a job is live on any replica or another sweep runs (see
    /// the module docs); on a store one process owns, [`Repository::open`]'s own sweep does this.
    pub fn sweep_shared(&self, grace: Duration) -> Result<SweepReport, StorageError> {
        if !self.store.is_shared() {
            return Ok(SweepReport::skipped("the store is not shared: opening it sweeps it"));
        }
        let key = Key::new(SWEEP_KEY)?;
        let token = new_id("sweep-");
        let ttl = lease_ttl();
        let mine = format!("{} {token}", now_unix_ms().saturating_add(ms(ttl)));
        if !self.store.put_if_absent(&key, mine.as_bytes())? {
            if self.store.get(&key)?.is_none_or(|b| live(&b)) {
                return Ok(SweepReport::skipped("another replica is sweeping"));
            }
            // A sweeper that died: take over (a second one taking over too is stopped by the token check).
            self.store.put(&key, mine.as_bytes())?;
        }
        let report = self.sweep_holding(&key, &token, ttl, grace);
        match self.store.get(&key) {
            Ok(Some(b)) if parse_sweep(&b).is_some_and(|(_, t)| t == token) => {
                if let Err(e) = self.store.delete(&key) {
                    tracing::warn!(error = %e, "cannot remove the sweep's lease; jobs wait until it runs out");
                }
            }
            Ok(_) => {}
            Err(e) => tracing::warn!(error = %e, "cannot read the sweep's lease; jobs wait until it runs out"),
        }
        let report = report?;
        let (removed, kept_young, skipped) = (report.removed, report.kept_young, &report.skipped);
        tracing::info!(removed, kept_young, ?skipped, "swept the shared store");
        Ok(report)
    }

    /// The sweep proper, with `sweep` written (see [`Repository::sweep_shared`]).
    fn sweep_holding(
        &self,
        key: &Key,
        token: &str,
        ttl: Duration,
        grace: Duration,
    ) -> Result<SweepReport, StorageError> {
        let live_jobs = lease::live_jobs(self.store.as_ref())?;
        if !live_jobs.is_empty() {
            return Ok(SweepReport::skipped(format!("jobs are running: {}", live_jobs.join(", "))));
        }
        let (subjects, bad_subjects) = self.load_all::<SubjectRecord>(SUBJECTS_PREFIX, |s| &s.id)?;
        let (targets, bad_targets) = self.load_all::<SubjectRecord>(TARGETS_PREFIX, |s| &s.id)?;
        if !bad_subjects.is_empty() || !bad_targets.is_empty() {
            return Ok(SweepReport::skipped("a record cannot be read and may name any blob; repair it first"));
        }
        let named: BTreeSet<&str> =
            subjects.iter().chain(&targets).flat_map(|s| s.artifacts.iter().map(|a| a.blob.hash.as_str())).collect();
        let mut unnamed = BTreeSet::new();
        for key in self.store.list(BLOBS_PREFIX)? {
            let name = &key.as_str()[BLOBS_PREFIX.len()..];
            let hash = [".gz", ".br"].iter().find_map(|s| name.strip_suffix(s)).unwrap_or(name);
            if validate_hash(hash).is_ok() && !named.contains(hash) {
                unnamed.insert(hash.to_owned());
            }
        }
        let mut report = SweepReport::default();
        let oldest_kept = now_unix_ms().saturating_sub(ms(grace));
        for hash in &unnamed {
            let mut newest = None;
            for encoding in [Encoding::Identity, Encoding::Brotli, Encoding::Gzip] {
                newest = newest.max(self.store.modified_unix_ms(&blob_key(hash, encoding)?)?);
            }
            if newest.is_some_and(|t| t >= oldest_kept) {
                report.kept_young += 1;
                continue;
            }
            if let Some(why) = self.renew_sweep(key, token, ttl)? {
                report.skipped = Some(why);
                return Ok(report);
            }
            // Identity first: while it exists, its variants must too.
            for encoding in [Encoding::Identity, Encoding::Brotli, Encoding::Gzip] {
                self.store.delete(&blob_key(hash, encoding)?)?;
            }
            report.removed += 1;
        }
        Ok(report)
    }

    /// Checks that `sweep` is still this sweeper's and live, and renews it when half its time is gone;
    /// why to stop otherwise.
    fn renew_sweep(&self, key: &Key, token: &str, ttl: Duration) -> Result<Option<String>, StorageError> {
        let now = now_unix_ms();
        match self.store.get(key)?.as_deref().and_then(parse_sweep) {
            Some((until, t)) if t == token && now <= until => {
                if until - now < ms(ttl) / 2 {
                    self.store.put(key, format!("{} {token}", now.saturating_add(ms(ttl))).as_bytes())?;
                }
                Ok(None)
            }
            Some((_, t)) if t == token => Ok(Some("the sweep stalled past its lease; jobs may have started".into())),
            _ => Ok(Some("another replica took the sweep over".into())),
        }
    }

    /// Whether a sweep is running on a shared store (always false on one a process owns).
    pub fn sweep_running(&self) -> Result<bool, StorageError> {
        if !self.store.is_shared() {
            return Ok(false);
        }
        Ok(self.store.get(&Key::new(SWEEP_KEY)?)?.is_some_and(|b| live(&b)))
    }

    /// Waits while a sweep runs on a shared store, looking again every 250 ms, until it ends, its lease runs
    /// out, or `stop` returns true. A job calls this after its lease is written and before it stores
    /// anything (see the module docs).
    pub fn wait_while_swept(&self, stop: &dyn Fn() -> bool) -> Result<(), StorageError> {
        let mut logged = false;
        while self.sweep_running()? && !stop() {
            if !logged {
                tracing::info!("waiting for another replica's sweep of orphan blobs to end");
                logged = true;
            }
            std::thread::sleep(WAIT_POLL);
        }
        Ok(())
    }
}
