//! Build jobs: a bounded number run at once on blocking threads; their state lives in a watch channel (for
//! polling and server-sent events) and is persisted at every stage change and at the end.
//!
//! **Across replicas** (a shared store): a job runs on the replica that started it, and the others know it
//! only by its record. [`JobManager::cancel`] there writes a cancel request that the running job polls
//! every [`REMOTE_CANCEL_POLL`] while it checks for a cancel; [`JobManager::updates`] there polls the
//! record every [`REMOTE_RECORD_POLL`], so it follows the job's stages (records are written at stage
//! boundaries, not at every fraction).

pub mod subject;
pub mod target;

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use futures_util::stream::BoxStream;

use tokio::sync::{OwnedSemaphorePermit, Semaphore, watch};

use crate::jobs::subject::{BuildConfig, BuildErrorKind, build_subject};
use crate::store::{JobRecord, JobState, Repository, new_id, now_unix_ms};
use gazeskin_pipeline::capture::CaptureSet;
use gazeskin_pipeline::capture::actor::{ActorConfig, VirtualActor};

use gazeskin_pipeline::progress::Progress;

use crate::store::StorageError;

/// How often a job on a shared store checks for a cancel request from another replica (one HEAD request):
/// such a cancel ends the job within this plus the job's own reaction to a cancel (a fraction of a second).
pub const REMOTE_CANCEL_POLL: Duration = Duration::from_millis(500);
/// How often [`JobManager::updates`] reads the record of a job that runs on another replica.
pub const REMOTE_RECORD_POLL: Duration = Duration::from_millis(250);

/// Why a job could not be started or looked up.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum JobError {
    /// Every job slot is taken; try again after `retry_after_s`.
    #[error("every job slot is taken; try again in {retry_after_s} s")]
    Busy {
        /// Seconds a client should wait.
        retry_after_s: u64,
    },
    /// The server is shutting down and starts no job.
    #[error("the server is shutting down")]
    ShuttingDown,
    /// Another job that produces the same subject or target is queued or running.
    #[error("{resource:?} is being built by another job")]
    Conflict {
        /// The subject or target id.
        resource: String,
    },
    /// Reading or writing the job's record failed.
    #[error(transparent)]
    Storage(#[from] StorageError),
}

/// One job the server knows in memory.
#[derive(Debug)]
struct JobHandle {
    tx: watch::Sender<JobRecord>,
    cancel: Arc<AtomicBool>,
}

/// Where a build's capture set comes from.
#[derive(Debug)]
pub enum CaptureSource {
    /// Uploaded and validated (boxed: a capture set is large next to the other variant).
    Upload(Box<CaptureSet>),
    /// Recorded from the virtual actor inside the job (the built-in default subject).
    VirtualActor(ActorConfig),
}

/// The work of one job; it reports progress (and learns of cancellation) through the context.
pub type JobWork = Box<dyn FnOnce(&JobContext<'_>) -> Result<(), JobFailure> + Send>;

/// Why a job did not succeed.
#[derive(Debug)]
pub struct JobFailure {
    /// Stopped by a cancel request or shutdown.
    pub cancelled: bool,
    /// What the job record tells clients: the whole reason when it is their input's fault, the reason
    /// without internals (paths, OS errors) when it is the server's; `None` when nothing more can be said.
    pub client_message: Option<String>,
    /// What the log gets.
    pub log: String,
}

impl JobFailure {
    /// The client's input could not be used; `message` is shown to them.
    pub fn client(message: String) -> JobFailure {
        JobFailure { cancelled: false, log: message.clone(), client_message: Some(message) }
    }

    /// The server failed; `log` goes to the log only, `reason` (with no internals) to the job record.
    pub fn internal(log: String, reason: String) -> JobFailure {
        JobFailure { cancelled: false, client_message: Some(reason), log }
    }

    /// Cancelled.
    pub fn cancelled() -> JobFailure {
        JobFailure { cancelled: true, client_message: None, log: "cancelled".to_string() }
    }
}

/// What a running job sees: progress reporting and cancellation.
pub struct JobContext<'a> {
    manager: &'a JobManager,
    handle: &'a JobHandle,
    job_id: String,
    last_stage: std::cell::RefCell<String>,
    /// When to look for another replica's cancel request next (shared stores only).
    next_remote_check: std::cell::Cell<Instant>,
}

impl JobContext<'_> {
    /// Reports `stage` at `fraction` of the whole job; false when the job should stop.
    pub fn progress(&self, stage: &str, fraction: f32) -> bool {
        self.handle.tx.send_modify(|r| {
            r.stage = stage.to_string();
            r.fraction = fraction.clamp(0.0, 1.0);
            r.updated_unix_ms = now_unix_ms();
        });
        let new_stage = *self.last_stage.borrow() != stage;
        if new_stage {
            *self.last_stage.borrow_mut() = stage.to_string();
            tracing::info!(stage, fraction, "job progress");
            if let Err(e) = self.manager.repo.put_job(&self.handle.tx.borrow()) {
                tracing::warn!(error = %e, "cannot persist job progress");
            }
        }
        !self.is_cancelled()
    }

    /// True once the job was asked to stop: here, or (on a shared store, looked up at most every
    /// [`REMOTE_CANCEL_POLL`]) by a request from another replica.
    pub fn is_cancelled(&self) -> bool {
        if self.handle.cancel.load(Ordering::SeqCst) {
            return true;
        }
        let repo = &self.manager.repo;
        if !repo.store().is_shared() || Instant::now() < self.next_remote_check.get() {
            return false;
        }
        self.next_remote_check.set(Instant::now() + REMOTE_CANCEL_POLL);
        match repo.cancel_requested(&self.job_id) {
            Ok(false) => false,
            Ok(true) => {
                tracing::info!("cancel requested by another replica");
                self.handle.cancel.store(true, Ordering::SeqCst);
                true
            }
            Err(e) => {
                // The store is unreachable for now: keep running and look again at the next poll.
                tracing::warn!(error = %e, "cannot look for a cancel request from another replica");
                false
            }
        }
    }

    /// Runs `f` with a [`Progress`] that reports to this job and is cancelled with it.
    pub fn with_progress<T>(&self, f: impl FnOnce(&mut Progress) -> T) -> T {
        let mut report = |stage: &str, fraction: f32| {
            self.progress(stage, fraction);
        };
        let cancel = || self.is_cancelled();
        f(&mut Progress::new(&mut report, &cancel))
    }
}

/// Runs and tracks build jobs.
#[derive(Debug)]
pub struct JobManager {
    repo: Arc<Repository>,
    build: BuildConfig,
    permits: Arc<Semaphore>,
    max_jobs: usize,
    jobs: Mutex<HashMap<String, Arc<JobHandle>>>,
    shutting_down: AtomicBool,
    running: Mutex<Vec<tokio::task::JoinHandle<()>>>,
}

/// Locks a mutex, recovering the data of a poisoned one (a panicking job must not take the server down).
fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl JobManager {
    /// A manager running at most `max_jobs` builds at once.
    pub fn new(repo: Arc<Repository>, build: BuildConfig, max_jobs: usize) -> JobManager {
        let max_jobs = max_jobs.max(1);
        JobManager {
            repo,
            build,
            permits: Arc::new(Semaphore::new(max_jobs)),
            max_jobs,
            jobs: Mutex::new(HashMap::new()),
            shutting_down: AtomicBool::new(false),
            running: Mutex::new(Vec::new()),
        }
    }

    /// The job's current record: from memory when this process runs or ran it, else from storage.
    pub fn get(&self, id: &str) -> Result<Option<JobRecord>, JobError> {
        if let Some(h) = lock(&self.jobs).get(id) {
            return Ok(Some(h.tx.borrow().clone()));
        }
        Ok(self.repo.job(id)?)
    }

    /// A receiver of the job's updates, when this process runs or ran it.
    pub fn subscribe(&self, id: &str) -> Option<watch::Receiver<JobRecord>> {
        lock(&self.jobs).get(id).map(|h| h.tx.subscribe())
    }

    /// All jobs, newest first.
    pub fn list(&self) -> Result<Vec<JobRecord>, JobError> {
        let mut all: HashMap<String, JobRecord> = self.repo.jobs()?.into_iter().map(|j| (j.id.clone(), j)).collect();
        for (id, h) in lock(&self.jobs).iter() {
            all.insert(id.clone(), h.tx.borrow().clone());
        }
        let mut v: Vec<JobRecord> = all.into_values().collect();
        v.sort_by(|a, b| b.created_unix_ms.cmp(&a.created_unix_ms).then(a.id.cmp(&b.id)));
        Ok(v)
    }

    /// Asks a job to stop; true when it is unfinished. A job this process runs is flagged at once; one that
    /// runs on another replica of a shared store gets a cancel request in the store, which that replica's
    /// job finds within [`REMOTE_CANCEL_POLL`] ([`Repository::request_cancel`]). Blocks on the store then.
    pub fn cancel(&self, id: &str) -> Result<bool, JobError> {
        if let Some(h) = lock(&self.jobs).get(id) {
            if h.tx.borrow().state.is_terminal() {
                return Ok(false);
            }
            h.cancel.store(true, Ordering::SeqCst);
            return Ok(true);
        }
        Ok(self.repo.request_cancel(id)?)
    }

    /// The job's record now, then each change, ending after its final state: from its watch channel when
    /// this process runs or ran it, else by reading its record every [`REMOTE_RECORD_POLL`] (another
    /// replica runs it). The remote stream also ends when the record goes away or cannot be read.
    pub fn updates(self: &Arc<Self>, current: JobRecord) -> BoxStream<'static, JobRecord> {
        use futures_util::StreamExt;
        if current.state.is_terminal() {
            return futures_util::stream::once(std::future::ready(current)).boxed();
        }
        if let Some(rx) = self.subscribe(&current.id) {
            let stream = futures_util::stream::unfold((rx, true, false), |(mut rx, first, done)| async move {
                if done || (!first && rx.changed().await.is_err()) {
                    return None;
                }
                let r = rx.borrow_and_update().clone();
                let terminal = r.state.is_terminal();
                Some((r, (rx, false, terminal)))
            });
            return stream.boxed();
        }
        let me = self.clone();
        let stream = futures_util::stream::unfold(Some((current, true)), move |state| {
            let me = me.clone();
            async move {
                let (last, first) = state?;
                if first {
                    return Some((last.clone(), Some((last, false))));
                }
                loop {
                    tokio::time::sleep(REMOTE_RECORD_POLL).await;
                    let (jobs, id) = (me.clone(), last.id.clone());
                    let read = tokio::task::spawn_blocking(move || jobs.get(&id)).await;
                    let next = match read {
                        Ok(Ok(Some(next))) => next,
                        Ok(Ok(None)) => return None,
                        Ok(Err(e)) => {
                            tracing::warn!(error = %e, job = %last.id, "cannot read a job's record for its events");
                            return None;
                        }
                        Err(e) => {
                            tracing::error!(error = %e, job = %last.id, "reading a job's record panicked");
                            return None;
                        }
                    };
                    if next != last {
                        let more = (!next.state.is_terminal()).then(|| (next.clone(), false));
                        return Some((next, more));
                    }
                }
            }
        });
        stream.boxed()
    }

    /// True while a job for `subject_id` is queued or running.
    pub fn is_building(&self, subject_id: &str) -> bool {
        lock(&self.jobs).values().any(|h| {
            let r = h.tx.borrow();
            r.subject_id.as_deref() == Some(subject_id) && !r.state.is_terminal()
        })
    }

    /// Starts building subject `subject_id` from `capture`; fails with 503 when every slot is taken.
    pub fn start_build(
        self: &Arc<Self>,
        subject_id: String,
        name: String,
        capture: CaptureSource,
    ) -> Result<JobRecord, JobError> {
        let repo = self.repo.clone();
        let build = self.build.clone();
        let id = subject_id.clone();
        self.start(
            "build_subject",
            subject_id,
            Box::new(move |ctx: &JobContext<'_>| {
                let capture = match capture {
                    CaptureSource::Upload(c) => *c,
                    CaptureSource::VirtualActor(config) => VirtualActor::new(config)
                        .map_err(|e| JobFailure::client(format!("virtual actor settings: {e}")))?
                        .capture(),
                };
                ctx.with_progress(|progress| build_subject(&repo, &id, &name, &capture, &build, progress))
                    .map(|_| ())
                    .map_err(|e| match e.kind() {
                        BuildErrorKind::BadCapture | BuildErrorKind::Exists => JobFailure::client(e.to_string()),
                        BuildErrorKind::Cancelled => JobFailure::cancelled(),
                        _ => JobFailure::internal(e.to_string(), e.public_reason()),
                    })
            }),
        )
    }

    /// Fails as [`JobManager::start`] would if no job could start now (every slot taken, or shutting down),
    /// so that an upload is refused before its body is read. A free slot now is no promise: `start` decides.
    pub fn check_capacity(&self) -> Result<(), JobError> {
        if self.shutting_down.load(Ordering::SeqCst) {
            return Err(JobError::ShuttingDown);
        }
        if self.permits.available_permits() == 0 {
            return Err(JobError::Busy { retry_after_s: 5 });
        }
        Ok(())
    }

    /// Starts a job running `work` on a blocking thread; `resource` is the subject (or target) it produces,
    /// for [`JobManager::is_building`]. Fails with 503 when every slot is taken.
    pub fn start(self: &Arc<Self>, kind: &str, resource: String, work: JobWork) -> Result<JobRecord, JobError> {
        if self.shutting_down.load(Ordering::SeqCst) {
            return Err(JobError::ShuttingDown);
        }
        let permit = self.permits.clone().try_acquire_owned().map_err(|_| JobError::Busy { retry_after_s: 5 })?;
        let now = now_unix_ms();
        let record = JobRecord {
            id: new_id("j-"),
            kind: kind.to_string(),
            subject_id: Some(resource),
            state: JobState::Queued,
            stage: "queued".to_string(),
            fraction: 0.0,
            error: None,
            created_unix_ms: now,
            updated_unix_ms: now,
        };
        let (tx, _) = watch::channel(record.clone());
        let handle = Arc::new(JobHandle { tx, cancel: Arc::new(AtomicBool::new(false)) });
        self.reserve(&record, &handle)?;
        // The first record, then (on a shared store) the claim on what the job makes: of two replicas
        // starting jobs for one id, the second is refused here (409) rather than at its commit.
        if let Err(e) = self.repo.put_job(&record).and_then(|()| self.repo.claim(&record)) {
            lock(&self.jobs).remove(&record.id);
            return Err(e.into());
        }
        let me = self.clone();
        let task = tokio::task::spawn_blocking(move || me.run(handle, permit, work));
        lock(&self.running).push(tokio::spawn(async move {
            if let Err(e) = task.await {
                tracing::error!(error = %e, "job panicked");
            }
        }));
        Ok(record)
    }

    /// Registers the job unless another live job produces the same resource: the check and the insert hold
    /// one lock, so of two requests for one id at the same moment exactly one starts.
    fn reserve(&self, record: &JobRecord, handle: &Arc<JobHandle>) -> Result<(), JobError> {
        let mut jobs = lock(&self.jobs);
        let taken = jobs.values().any(|h| {
            let r = h.tx.borrow();
            r.subject_id == record.subject_id && !r.state.is_terminal()
        });
        if taken {
            return Err(JobError::Conflict { resource: record.subject_id.clone().unwrap_or_default() });
        }
        jobs.insert(record.id.clone(), handle.clone());
        Ok(())
    }

    fn run(&self, handle: Arc<JobHandle>, _permit: OwnedSemaphorePermit, work: JobWork) {
        let (job_id, resource) = {
            let r = handle.tx.borrow();
            (r.id.clone(), r.subject_id.clone().unwrap_or_default())
        };
        let span = tracing::info_span!("job", id = %job_id, resource = %resource);
        let _enter = span.enter();
        let update = |f: &mut dyn FnMut(&mut JobRecord)| {
            handle.tx.send_modify(|r| {
                f(r);
                r.updated_unix_ms = now_unix_ms();
            });
        };
        update(&mut |r| {
            r.state = JobState::Running;
            r.stage = "start".to_string();
        });
        let ctx = JobContext {
            manager: self,
            handle: &handle,
            job_id: job_id.clone(),
            last_stage: std::cell::RefCell::new(String::new()),
            next_remote_check: std::cell::Cell::new(Instant::now()),
        };
        // On a shared store nothing is stored while a replica sweeps orphan blobs (`store::sweep`): this
        // job's lease is written, so a sweep that starts now gives up.
        let result = match self.repo.wait_while_swept(&|| handle.cancel.load(Ordering::SeqCst)) {
            Ok(()) => work(&ctx),
            Err(e) => Err(JobFailure::internal(
                format!("cannot check the store for a running sweep: {e}"),
                "the store could not be read; submit it again".to_string(),
            )),
        };
        update(&mut |r| {
            r.stage = "done".to_string();
            match &result {
                Ok(()) => {
                    r.state = JobState::Succeeded;
                    r.fraction = 1.0;
                }
                Err(f) if f.cancelled => {
                    r.state = JobState::Cancelled;
                    r.error = Some(if self.shutting_down.load(Ordering::SeqCst) {
                        "cancelled by server shutdown; submit it again".to_string()
                    } else {
                        "cancelled on request".to_string()
                    });
                }
                Err(f) => {
                    r.state = JobState::Failed;
                    r.error = Some(f.client_message.clone().unwrap_or_else(|| {
                        "internal error while running the job; the server log has the details".to_string()
                    }));
                }
            }
        });
        match &result {
            Ok(()) => tracing::info!("job succeeded"),
            Err(f) => tracing::warn!(error = %f.log, cancelled = f.cancelled, "job did not succeed"),
        }
        if let Err(e) = self.repo.put_job(&handle.tx.borrow()) {
            tracing::error!(error = %e, "cannot persist the job's final state");
        }
    }

    /// Stops taking jobs, cancels the running ones and waits up to `grace` for them to stop.
    pub async fn shutdown(&self, grace: Duration) {
        self.shutting_down.store(true, Ordering::SeqCst);
        for h in lock(&self.jobs).values() {
            h.cancel.store(true, Ordering::SeqCst);
        }
        let tasks: Vec<_> = std::mem::take(&mut *lock(&self.running));
        let all = futures_util::future::join_all(tasks);
        if tokio::time::timeout(grace, all).await.is_err() {
            tracing::warn!(?grace, "jobs did not stop within the shutdown grace period");
        }
    }

    /// The settings every build runs with (what an upload is checked against before its job starts).
    pub fn build_config(&self) -> &BuildConfig {
        &self.build
    }

    /// Most jobs that run at once.
    pub fn max_jobs(&self) -> usize {
        self.max_jobs
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::LocalDirStore;

    fn ended(jobs: &JobManager, id: &str) -> bool {
        jobs.get(id).unwrap().is_some_and(|r| r.state.is_terminal())
    }

    #[tokio::test]
    async fn a_second_job_for_a_resource_in_progress_is_a_conflict() {
        let dir = std::env::temp_dir().join(format!("gazeskin-jobs-{}", std::process::id()));
        let store = Arc::new(LocalDirStore::open(&dir).unwrap());
        let (repo, _) = Repository::open(store).unwrap();
        let jobs = Arc::new(JobManager::new(Arc::new(repo), BuildConfig::default(), 4));
        let (release, wait) = std::sync::mpsc::channel::<()>();
        let first = jobs
            .start(
                "test",
                "twin".into(),
                Box::new(move |_| {
                    let _ = wait.recv();
                    Ok(())
                }),
            )
            .unwrap();
        let again = jobs.start("test", "twin".into(), Box::new(|_| Ok(())));
        assert!(matches!(again, Err(JobError::Conflict { ref resource }) if resource == "twin"), "{again:?}");
        let other = jobs.start("test", "other".into(), Box::new(|_| Ok(()))).unwrap();
        release.send(()).unwrap();
        let t0 = std::time::Instant::now();
        while !(ended(&jobs, &first.id) && ended(&jobs, &other.id)) {
            assert!(t0.elapsed() < Duration::from_secs(10), "the jobs did not end");
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        // Once the first has ended the id may start a job again (whether it exists is the store's to say).
        assert!(jobs.start("test", "twin".into(), Box::new(|_| Ok(()))).is_ok());
        jobs.shutdown(Duration::from_secs(5)).await;
        let _ = std::fs::remove_dir_all(&dir);
    }
}
