//! Upload bodies: streamed into a staged temporary file in the data directory as they arrive, their bytes
//! counted against one budget shared by every request in flight.
//!
//! **Memory invariant:** the bytes of upload bodies that requests hold (staged on disk, read back to be
//! parsed, or small fields in memory) never sum to more than [`UploadBudget`]'s limit; a request whose
//! declared Content-Length, or whose next chunk, does not fit gets 503 with Retry-After. A staged file is
//! removed when its [`Staged`] drops: on success, on error and when the client goes away (the request
//! future is dropped); a crash leaves a temporary file that [`crate::store::LocalDirStore::open`] sweeps.

use std::error::Error;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};

use axum::http::{HeaderMap, header};
use bytes::Bytes;
use futures_util::{Stream, StreamExt};
use tokio::io::AsyncWriteExt;

use super::error::AppError;

/// Seconds a client refused for the upload budget should wait: an upload in flight takes about that long
/// to arrive and be parsed.
const RETRY_AFTER_S: u64 = 2;

/// Write buffer of a staged file: large enough that chunks of a few KiB become few writes.
const WRITE_BUFFER_BYTES: usize = 256 << 10;

/// Name of the staging directory under the data directory.
const STAGING_DIR: &str = "uploads";

/// The byte budget of upload bodies in flight across requests.
#[derive(Debug)]
pub(crate) struct UploadBudget {
    limit: usize,
    used: AtomicUsize,
}

impl UploadBudget {
    /// A budget of `limit_bytes`.
    fn new(limit_bytes: usize) -> Arc<UploadBudget> {
        Arc::new(UploadBudget { limit: limit_bytes, used: AtomicUsize::new(0) })
    }

    /// Takes `n` bytes of the budget when they fit.
    fn try_take(&self, n: usize) -> bool {
        self.used
            .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |used| used.checked_add(n).filter(|&t| t <= self.limit))
            .is_ok()
    }
}

/// A request's share of the [`UploadBudget`], given back on drop.
#[derive(Debug)]
pub(crate) struct Reservation {
    budget: Arc<UploadBudget>,
    reserved: usize,
    used: usize,
}

impl Reservation {
    /// Counts `n` more bytes of the body, reserving more of the budget when they exceed the reservation.
    fn consume(&mut self, n: usize) -> Result<(), AppError> {
        self.used = self.used.saturating_add(n);
        if self.used > self.reserved {
            let more = self.used - self.reserved;
            if !self.budget.try_take(more) {
                return Err(AppError::UploadsBusy { retry_after_s: RETRY_AFTER_S });
            }
            self.reserved += more;
        }
        Ok(())
    }
}

impl Drop for Reservation {
    fn drop(&mut self) {
        self.budget.used.fetch_sub(self.reserved, Ordering::SeqCst);
    }
}

/// Where uploads are staged (`<data dir>/uploads`) and the budget they count against.
#[derive(Debug)]
pub(crate) struct Uploads {
    dir: PathBuf,
    budget: Arc<UploadBudget>,
}

impl Uploads {
    /// Staging under `data_dir` with a budget of `limit_bytes`, but at least `max_upload_bytes` (a budget
    /// smaller than one upload would refuse the largest uploads forever).
    pub(crate) fn new(data_dir: &Path, limit_bytes: usize, max_upload_bytes: usize) -> Uploads {
        Uploads { dir: data_dir.join(STAGING_DIR), budget: UploadBudget::new(limit_bytes.max(max_upload_bytes)) }
    }

    /// Reserves the request's declared Content-Length (nothing when it declares none: chunks reserve as they
    /// arrive); 503 when it does not fit.
    pub(crate) fn reserve(&self, headers: &HeaderMap) -> Result<Reservation, AppError> {
        let declared = headers
            .get(header::CONTENT_LENGTH)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.trim().parse::<usize>().ok())
            .unwrap_or(0);
        if !self.budget.try_take(declared) {
            return Err(AppError::UploadsBusy { retry_after_s: RETRY_AFTER_S });
        }
        Ok(Reservation { budget: self.budget.clone(), reserved: declared, used: 0 })
    }

    /// Streams `chunks` into a new staged file, counting them against `reservation`; `on_error` turns a
    /// failed read (the body deadline, the size limit, a broken body) into the answer.
    pub(crate) async fn stage<E>(
        &self,
        chunks: impl Stream<Item = Result<Bytes, E>>,
        reservation: &mut Reservation,
        on_error: impl Fn(E) -> AppError,
    ) -> Result<Staged, AppError> {
        let (mut staged, file) = Staged::create(&self.dir).await?;
        let mut out = tokio::io::BufWriter::with_capacity(WRITE_BUFFER_BYTES, file);
        let mut chunks = std::pin::pin!(chunks);
        let mut len = 0u64;
        while let Some(chunk) = chunks.next().await {
            let chunk = chunk.map_err(&on_error)?;
            reservation.consume(chunk.len())?;
            out.write_all(&chunk).await.map_err(|e| io_error(&e))?;
            len += chunk.len() as u64;
        }
        out.flush().await.map_err(|e| io_error(&e))?;
        staged.len = len;
        Ok(staged)
    }
}

/// Collects a small part of a body in memory, counting it against `reservation`.
pub(crate) async fn collect<E>(
    chunks: impl Stream<Item = Result<Bytes, E>>,
    reservation: &mut Reservation,
    on_error: impl Fn(E) -> AppError,
) -> Result<Vec<u8>, AppError> {
    let mut chunks = std::pin::pin!(chunks);
    let mut out = Vec::new();
    while let Some(chunk) = chunks.next().await {
        let chunk = chunk.map_err(&on_error)?;
        reservation.consume(chunk.len())?;
        out.extend_from_slice(&chunk);
    }
    Ok(out)
}

/// A body staged in a temporary file; the file is removed on drop.
#[derive(Debug)]
pub(crate) struct Staged {
    path: PathBuf,
    len: u64,
}

impl Staged {
    /// A new empty file in `dir`, named like the store's temporary files (`.<name>.tmp-<pid>-<n>`).
    async fn create(dir: &Path) -> Result<(Staged, tokio::fs::File), AppError> {
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        tokio::fs::create_dir_all(dir).await.map_err(|e| io_error(&e))?;
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let path = dir.join(format!(".upload.tmp-{}-{n}", std::process::id()));
        let file =
            tokio::fs::OpenOptions::new().write(true).create_new(true).open(&path).await.map_err(|e| io_error(&e))?;
        // From here on the drop of `Staged` removes the file, whatever happens to the request (one dropped
        // during the open itself may leave an empty file, which the next start sweeps).
        Ok((Staged { path, len: 0 }, file))
    }

    /// Bytes staged.
    pub(crate) fn len(&self) -> u64 {
        self.len
    }

    /// The staged bytes, read back whole (blocking: call it off the async threads).
    pub(crate) fn read(&self) -> Result<Vec<u8>, AppError> {
        std::fs::read(&self.path).map_err(|e| io_error(&e))
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        if let Err(e) = std::fs::remove_file(&self.path)
            && e.kind() != io::ErrorKind::NotFound
        {
            tracing::warn!(path = %self.path.display(), error = %e, "cannot remove a staged upload");
        }
    }
}

fn io_error(e: &io::Error) -> AppError {
    AppError::Internal(format!("staging an upload: {e}"))
}

/// 408 or 413 when `e`'s chain holds the body deadline's or the size limit's error; `None` otherwise.
pub(crate) fn deadline_or_limit(e: &(dyn Error + 'static)) -> Option<AppError> {
    let mut source = Some(e);
    while let Some(err) = source {
        if err.downcast_ref::<tower_http::timeout::TimeoutError>().is_some() {
            return Some(AppError::Timeout);
        }
        if err.downcast_ref::<http_body_util::LengthLimitError>().is_some() {
            return Some(AppError::PayloadTooLarge);
        }
        source = err.source();
    }
    None
}
