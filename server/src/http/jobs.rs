//! Build jobs: a bounded number run at once on blocking threads; their state lives in a watch channel (for
//! polling and server-sent events) and is persisted at every stage change and at the end.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::{OwnedSemaphorePermit, Semaphore, watch};

use crate::actor::{ActorConfig, VirtualActor};
use crate::build::{BuildConfig, BuildErrorKind, BuildStage, build_subject};
use crate::capture::CaptureSet;
use crate::storage::{JobRecord, JobState, Repository, new_id, now_unix_ms};

use super::error::AppError;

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
    pub fn get(&self, id: &str) -> Result<Option<JobRecord>, AppError> {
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
    pub fn list(&self) -> Result<Vec<JobRecord>, AppError> {
        let mut all: HashMap<String, JobRecord> = self.repo.jobs()?.into_iter().map(|j| (j.id.clone(), j)).collect();
        for (id, h) in lock(&self.jobs).iter() {
            all.insert(id.clone(), h.tx.borrow().clone());
        }
        let mut v: Vec<JobRecord> = all.into_values().collect();
        v.sort_by(|a, b| b.created_unix_ms.cmp(&a.created_unix_ms).then(a.id.cmp(&b.id)));
        Ok(v)
    }

    /// Asks a job to stop; true when it was running here and not finished.
    pub fn cancel(&self, id: &str) -> bool {
        match lock(&self.jobs).get(id) {
            Some(h) if !h.tx.borrow().state.is_terminal() => {
                h.cancel.store(true, Ordering::SeqCst);
                true
            }
            _ => false,
        }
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
    ) -> Result<JobRecord, AppError> {
        if self.shutting_down.load(Ordering::SeqCst) {
            return Err(AppError::ShuttingDown);
        }
        let permit = self.permits.clone().try_acquire_owned().map_err(|_| AppError::Busy { retry_after_s: 5 })?;
        let now = now_unix_ms();
        let record = JobRecord {
            id: new_id("j-"),
            kind: "build_subject".to_string(),
            subject_id: Some(subject_id.clone()),
            state: JobState::Queued,
            stage: "queued".to_string(),
            fraction: 0.0,
            error: None,
            created_unix_ms: now,
            updated_unix_ms: now,
        };
        self.repo.put_job(&record)?;
        let (tx, _) = watch::channel(record.clone());
        let handle = Arc::new(JobHandle { tx, cancel: Arc::new(AtomicBool::new(false)) });
        lock(&self.jobs).insert(record.id.clone(), handle.clone());
        let me = self.clone();
        let task = tokio::task::spawn_blocking(move || me.run(handle, permit, subject_id, name, capture));
        lock(&self.running).push(tokio::spawn(async move {
            if let Err(e) = task.await {
                tracing::error!(error = %e, "build job panicked");
            }
        }));
        Ok(record)
    }

    fn run(
        &self,
        handle: Arc<JobHandle>,
        _permit: OwnedSemaphorePermit,
        subject_id: String,
        name: String,
        capture: CaptureSource,
    ) {
        let job_id = handle.tx.borrow().id.clone();
        let span = tracing::info_span!("job", id = %job_id, subject = %subject_id);
        let _enter = span.enter();
        let mut last_stage: Option<BuildStage> = None;
        let mut last_logged = -1.0f32;
        let update = |f: &mut dyn FnMut(&mut JobRecord)| {
            handle.tx.send_modify(|r| {
                f(r);
                r.updated_unix_ms = now_unix_ms();
            });
        };
        update(&mut |r| {
            r.state = JobState::Running;
            r.stage = "validate".to_string();
        });
        let capture = match capture {
            CaptureSource::Upload(c) => Ok(*c),
            CaptureSource::VirtualActor(config) => VirtualActor::new(config).map(|a| a.capture()),
        };
        let capture = match capture {
            Ok(c) => c,
            Err(e) => {
                update(&mut |r| {
                    r.state = JobState::Failed;
                    r.stage = "done".to_string();
                    r.error = Some(format!("virtual actor settings: {e}"));
                });
                let _ = self.repo.put_job(&handle.tx.borrow());
                return;
            }
        };
        let result = build_subject(&self.repo, &subject_id, &name, &capture, &self.build, &mut |stage, fraction| {
            update(&mut |r| {
                r.stage = stage.name().to_string();
                r.fraction = fraction;
            });
            if last_stage != Some(stage) {
                last_stage = Some(stage);
                tracing::info!(stage = stage.name(), fraction, "job progress");
                if let Err(e) = self.repo.put_job(&handle.tx.borrow()) {
                    tracing::warn!(error = %e, "cannot persist job progress");
                }
            } else if fraction - last_logged >= 0.1 {
                last_logged = fraction;
                tracing::debug!(stage = stage.name(), fraction, "job progress");
            }
            !handle.cancel.load(Ordering::SeqCst)
        });
        update(&mut |r| match &result {
            Ok(_) => {
                r.state = JobState::Succeeded;
                r.stage = "done".to_string();
                r.fraction = 1.0;
            }
            Err(e) => {
                r.state = if e.kind == BuildErrorKind::Cancelled { JobState::Cancelled } else { JobState::Failed };
                r.stage = "done".to_string();
                r.error = Some(match e.kind {
                    BuildErrorKind::BadCapture => e.message.clone(),
                    BuildErrorKind::Cancelled if self.shutting_down.load(Ordering::SeqCst) => {
                        "cancelled by server shutdown; submit it again".to_string()
                    }
                    BuildErrorKind::Cancelled => "cancelled on request".to_string(),
                    _ => "internal error while building the subject; the server log has the details".to_string(),
                });
            }
        });
        match &result {
            Ok(_) => tracing::info!("job succeeded"),
            Err(e) => tracing::warn!(error = %e.message, "job did not succeed"),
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

    /// Most jobs that run at once.
    pub fn max_jobs(&self) -> usize {
        self.max_jobs
    }
}
