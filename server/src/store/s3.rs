//! [`S3Store`]: the [`ObjectStore`] seam on an S3-compatible bucket (AWS S3, MinIO, Ceph, R2, moto), through
//! the `object_store` crate's S3 client.
//!
//! Keys live under `s3://BUCKET/PREFIX/<key>`. A put is atomic on S3 (a reader sees the old object or the
//! whole new one) and durable once it is acknowledged. [`ObjectStore::put_if_absent`] is a conditional write
//! (`PutMode::Create`, `If-None-Match: *`): of two replicas creating one record, exactly one succeeds.
//!
//! **Sync over async.** The seam is synchronous (the jobs call it on blocking threads, the handlers through
//! `spawn_blocking`) while `object_store` is async. Each store owns a small tokio runtime of its own
//! ([`N_IO_THREADS`] threads) that runs every request; a call spawns its future there and waits on a
//! standard channel. That never nests runtimes: `Handle::block_on` would panic when it is reached from
//! inside an async task (the server still makes a few storage calls there, like the first record of a job,
//! which the local store also does synchronously), whereas waiting on a channel only blocks the calling
//! thread for the one request, and the request itself makes progress on the store's own threads.
//!
//! Configuration is the standard AWS environment (`AWS_ENDPOINT_URL`, `AWS_ACCESS_KEY_ID`,
//! `AWS_SECRET_ACCESS_KEY`, `AWS_REGION`, `AWS_ALLOW_HTTP`, ...) read by `AmazonS3Builder::from_env`, with
//! [`S3Config::options`] on top (the tests point a store at their own endpoint that way).

use std::fmt;
use std::future::Future;
use std::time::Duration;

use futures_util::TryStreamExt;
use object_store::ObjectStore as _;
use object_store::aws::{AmazonS3, AmazonS3Builder, AmazonS3ConfigKey};
use object_store::path::Path as ObjectPath;
use object_store::{ClientConfigKey, ObjectStoreExt, PutMode, PutOptions, PutPayload, RetryConfig};

use super::{Key, ObjectStore, StorageError, StorageErrorKind, shown};

/// Threads of each store's own runtime: they only wait on the network.
const N_IO_THREADS: usize = 2;
/// Retries of a failed request (connection errors, 5xx, throttling), within [`RETRY_TIMEOUT`].
const MAX_RETRIES: usize = 3;
/// How long a request is retried before its error is returned: short enough that a server pointed at an
/// unreachable endpoint says so within seconds instead of minutes (the crate's default is 3 minutes).
const RETRY_TIMEOUT: Duration = Duration::from_secs(10);
/// Connect timeout unless `AWS_CONNECT_TIMEOUT` sets one.
const CONNECT_TIMEOUT: &str = "5s";

/// Where an [`S3Store`] lives and how to reach it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct S3Config {
    /// The bucket (it must exist: the server never creates buckets).
    pub bucket: String,
    /// The key prefix inside the bucket, without leading or trailing `/`; empty for the bucket's root.
    pub prefix: String,
    /// `object_store` S3 settings (names like `aws_endpoint`, `aws_access_key_id`) applied on top of the
    /// environment.
    pub options: Vec<(String, String)>,
}

impl S3Config {
    /// Parses `s3://BUCKET` or `s3://BUCKET/PREFIX` (the prefix follows the rules of store keys).
    pub fn from_url(url: &str) -> Result<S3Config, StorageError> {
        let bad = |why: &str| {
            StorageError::new(
                StorageErrorKind::InvalidKey,
                format!(
                    "invalid store url '{}': {why}; give s3://BUCKET or s3://BUCKET/PREFIX, for example \
                     s3://gazeskin/prod",
                    shown(url)
                ),
            )
        };
        let rest = url.strip_prefix("s3://").ok_or_else(|| bad("it does not begin with s3://"))?;
        let (bucket, prefix) = rest.split_once('/').unwrap_or((rest, ""));
        let prefix = prefix.trim_end_matches('/');
        let bucket_ok = (3..=63).contains(&bucket.len())
            && bucket.bytes().all(|b| matches!(b, b'a'..=b'z' | b'0'..=b'9' | b'.' | b'-'))
            && !bucket.starts_with(['.', '-'])
            && !bucket.ends_with(['.', '-']);
        if !bucket_ok {
            return Err(bad("a bucket name is 3 to 63 characters of a-z, 0-9, '.' and '-'"));
        }
        if !prefix.is_empty() {
            Key::new(prefix).map_err(|e| bad(&format!("its prefix is not usable: {}", e.message)))?;
        }
        Ok(S3Config { bucket: bucket.to_owned(), prefix: prefix.to_owned(), options: Vec::new() })
    }

    /// `s3://BUCKET/PREFIX`, for messages.
    pub fn url(&self) -> String {
        if self.prefix.is_empty() {
            format!("s3://{}", self.bucket)
        } else {
            format!("s3://{}/{}", self.bucket, self.prefix)
        }
    }
}

/// An [`ObjectStore`] on an S3-compatible bucket; see the module docs.
pub struct S3Store {
    s3: AmazonS3,
    config: S3Config,
    endpoint: String,
    /// Runs every request; `None` only while the store is dropped (see `Drop`).
    runtime: Option<tokio::runtime::Runtime>,
}

impl fmt::Debug for S3Store {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("S3Store").field("url", &self.config.url()).field("endpoint", &self.endpoint).finish()
    }
}

impl Drop for S3Store {
    fn drop(&mut self) {
        // Dropping a runtime blocks until its threads stop, which panics inside an async task (a server's
        // state is often dropped there); its threads only wait on sockets, so let them go in the background.
        if let Some(runtime) = self.runtime.take() {
            runtime.shutdown_background();
        }
    }
}

/// The error and its sources, joined by ": " (object_store's own message hides the OS error in a source).
fn chain(e: &(dyn std::error::Error + 'static)) -> String {
    let mut out = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        let text = s.to_string();
        if !out.contains(&text) {
            out.push_str(": ");
            out.push_str(&text);
        }
        source = s.source();
    }
    out
}

impl S3Store {
    /// Opens the store: builds the S3 client from the environment and `config.options`, then lists the
    /// prefix once so that a missing bucket, a wrong endpoint or bad credentials fail here, with a message
    /// that says which and how to fix it, rather than in the first request.
    pub fn open(config: &S3Config) -> Result<S3Store, StorageError> {
        let mut builder = AmazonS3Builder::from_env();
        for (name, value) in &config.options {
            let key: AmazonS3ConfigKey = name.parse().map_err(|e| {
                StorageError::new(StorageErrorKind::InvalidKey, format!("unknown S3 setting '{}': {e}", shown(name)))
            })?;
            builder = builder.with_config(key, value);
        }
        check_credentials(&builder)?;
        let connect_timeout = AmazonS3ConfigKey::Client(ClientConfigKey::ConnectTimeout);
        if builder.get_config_value(&connect_timeout).is_none() {
            builder = builder.with_config(connect_timeout, CONNECT_TIMEOUT);
        }
        let endpoint = builder
            .get_config_value(&AmazonS3ConfigKey::Endpoint)
            .unwrap_or_else(|| "the AWS S3 endpoint of AWS_REGION".to_owned());
        let retry = RetryConfig { max_retries: MAX_RETRIES, retry_timeout: RETRY_TIMEOUT, ..RetryConfig::default() };
        let s3 = builder.with_bucket_name(&config.bucket).with_retry(retry).build().map_err(|e| {
            StorageError::new(
                StorageErrorKind::Io,
                format!(
                    "cannot configure the S3 store {}: {}; check the AWS_* environment variables \
                     (AWS_ENDPOINT_URL, AWS_REGION, AWS_ALLOW_HTTP=true for a plain-http endpoint)",
                    config.url(),
                    chain(&e)
                ),
            )
        })?;
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(N_IO_THREADS)
            .thread_name("gazeskin-s3")
            .enable_all()
            .build()
            .map_err(|e| {
                StorageError::new(StorageErrorKind::Io, format!("cannot start the S3 client's threads: {e}"))
            })?;
        let store = S3Store { s3, config: config.clone(), endpoint, runtime: Some(runtime) };
        store.probe()?;
        Ok(store)
    }

    /// The bucket and prefix.
    pub fn config(&self) -> &S3Config {
        &self.config
    }

    /// One listing of the prefix; its failure is the open's error, classified.
    fn probe(&self) -> Result<(), StorageError> {
        let s3 = self.s3.clone();
        let prefix = self.dir_path("");
        let result = self.block(async move {
            let prefix = (!prefix.as_ref().is_empty()).then_some(prefix);
            s3.list_with_delimiter(prefix.as_ref()).await.map(|_| ())
        })?;
        result.map_err(|e| {
            let detail = chain(&e);
            let hint = if matches!(e, object_store::Error::NotFound { .. }) || detail.contains("NoSuchBucket") {
                format!(
                    "bucket '{}' does not exist at {}; create it first (gazeskin never creates buckets), or fix \
                     the bucket in --store",
                    self.config.bucket, self.endpoint
                )
            } else if matches!(
                e,
                object_store::Error::PermissionDenied { .. } | object_store::Error::Unauthenticated { .. }
            ) || ["403", "InvalidAccessKeyId", "SignatureDoesNotMatch", "AccessDenied"]
                .iter()
                .any(|s| detail.contains(s))
            {
                format!(
                    "{} refused the credentials; check AWS_ACCESS_KEY_ID and AWS_SECRET_ACCESS_KEY (and \
                     AWS_SESSION_TOKEN for temporary ones) and that they may read and write the bucket",
                    self.endpoint
                )
            } else {
                format!(
                    "cannot reach {}; check AWS_ENDPOINT_URL (AWS_ALLOW_HTTP=true for a plain-http endpoint), \
                     AWS_REGION and that the store is running",
                    self.endpoint
                )
            };
            StorageError::new(
                StorageErrorKind::Io,
                format!("cannot open the S3 store {}: {hint} (the client said: {detail})", self.config.url()),
            )
        })
    }

    /// Runs `future` on the store's runtime and waits for it on this thread (see the module docs).
    fn block<T: Send + 'static>(&self, future: impl Future<Output = T> + Send + 'static) -> Result<T, StorageError> {
        let stopped = || {
            StorageError::new(
                StorageErrorKind::Io,
                "the S3 client's threads stopped before a request finished; restart the server",
            )
        };
        let runtime = self.runtime.as_ref().ok_or_else(stopped)?;
        let (tx, rx) = std::sync::mpsc::sync_channel(1);
        runtime.spawn(async move {
            let _ = tx.send(future.await);
        });
        // A request that panicked drops the sender: an error, not a hang.
        rx.recv().map_err(|_| stopped())
    }

    /// The object path of `key`: `PREFIX/key`.
    fn path(&self, key: &Key) -> ObjectPath {
        self.dir_path(key.as_str())
    }

    /// The object path of a key or a key's directory part (possibly empty).
    fn dir_path(&self, rel: &str) -> ObjectPath {
        let full = match (self.config.prefix.is_empty(), rel.is_empty()) {
            (true, _) => rel.to_owned(),
            (false, true) => self.config.prefix.clone(),
            (false, false) => format!("{}/{rel}", self.config.prefix),
        };
        // Keys and the prefix are validated: plain ASCII segments that need no escaping.
        ObjectPath::from(full)
    }

    /// A request's error: the object, the client's words and a hint.
    fn error(&self, what: &str, key: &str, e: &object_store::Error) -> StorageError {
        let hint = match e {
            object_store::Error::PermissionDenied { .. } | object_store::Error::Unauthenticated { .. } => {
                "check AWS_ACCESS_KEY_ID and AWS_SECRET_ACCESS_KEY and the bucket's policy"
            }
            _ => "check that the S3 endpoint is reachable (AWS_ENDPOINT_URL) and the bucket exists",
        };
        StorageError::new(
            StorageErrorKind::Io,
            format!("error {what} '{key}' in the S3 store {}: {}; {hint}", self.config.url(), chain(e)),
        )
    }

    fn put_with(
        &self,
        key: &Key,
        bytes: &[u8],
        mode: PutMode,
    ) -> Result<Result<(), object_store::Error>, StorageError> {
        let s3 = self.s3.clone();
        let path = self.path(key);
        let payload = PutPayload::from(bytes.to_vec());
        let opts = PutOptions { mode, ..PutOptions::default() };
        self.block(async move { s3.put_opts(&path, payload, opts).await.map(|_| ()) })
    }
}

/// Fails unless the environment and the options name credentials: without them the client would fall back
/// to the EC2 instance metadata endpoint and fail, after its timeouts, with a message about that endpoint.
/// Instance credentials are used when `AWS_METADATA_ENDPOINT` is set explicitly.
fn check_credentials(builder: &AmazonS3Builder) -> Result<(), StorageError> {
    let has = |key: AmazonS3ConfigKey| builder.get_config_value(&key).is_some_and(|v| !v.is_empty());
    let key_id = has(AmazonS3ConfigKey::AccessKeyId);
    let secret = has(AmazonS3ConfigKey::SecretAccessKey);
    let missing = |what: &str| {
        StorageError::new(
            StorageErrorKind::Io,
            format!(
                "no usable S3 credentials: {what}; set AWS_ACCESS_KEY_ID and AWS_SECRET_ACCESS_KEY (or \
                 AWS_WEB_IDENTITY_TOKEN_FILE with AWS_ROLE_ARN, AWS_CONTAINER_CREDENTIALS_RELATIVE_URI, or \
                 AWS_METADATA_ENDPOINT for instance credentials)"
            ),
        )
    };
    match (key_id, secret) {
        (true, true) => Ok(()),
        (true, false) => Err(missing("AWS_ACCESS_KEY_ID is set but AWS_SECRET_ACCESS_KEY is not")),
        (false, true) => Err(missing("AWS_SECRET_ACCESS_KEY is set but AWS_ACCESS_KEY_ID is not")),
        (false, false) => {
            let other = has(AmazonS3ConfigKey::WebIdentityTokenFile)
                || has(AmazonS3ConfigKey::ContainerCredentialsRelativeUri)
                || has(AmazonS3ConfigKey::ContainerCredentialsFullUri)
                || has(AmazonS3ConfigKey::MetadataEndpoint)
                || builder.get_config_value(&AmazonS3ConfigKey::SkipSignature).is_some_and(|v| v == "true");
            if other { Ok(()) } else { Err(missing("none are set")) }
        }
    }
}

impl ObjectStore for S3Store {
    fn put(&self, key: &Key, bytes: &[u8]) -> Result<(), StorageError> {
        self.put_with(key, bytes, PutMode::Overwrite)?.map_err(|e| self.error("writing", key.as_str(), &e))
    }

    fn put_if_absent(&self, key: &Key, bytes: &[u8]) -> Result<bool, StorageError> {
        match self.put_with(key, bytes, PutMode::Create)? {
            Ok(()) => Ok(true),
            Err(object_store::Error::AlreadyExists { .. } | object_store::Error::Precondition { .. }) => Ok(false),
            Err(e) => Err(self.error("creating", key.as_str(), &e)),
        }
    }

    fn get(&self, key: &Key) -> Result<Option<Vec<u8>>, StorageError> {
        let s3 = self.s3.clone();
        let path = self.path(key);
        let result = self.block(async move {
            match s3.get(&path).await {
                Ok(r) => r.bytes().await.map(|b| Some(b.to_vec())),
                Err(object_store::Error::NotFound { .. }) => Ok(None),
                Err(e) => Err(e),
            }
        })?;
        result.map_err(|e| self.error("reading", key.as_str(), &e))
    }

    fn len(&self, key: &Key) -> Result<Option<u64>, StorageError> {
        let s3 = self.s3.clone();
        let path = self.path(key);
        let result = self.block(async move {
            match s3.head(&path).await {
                Ok(meta) => Ok(Some(meta.size)),
                Err(object_store::Error::NotFound { .. }) => Ok(None),
                Err(e) => Err(e),
            }
        })?;
        result.map_err(|e| self.error("reading metadata of", key.as_str(), &e))
    }

    fn modified_unix_ms(&self, key: &Key) -> Result<Option<u64>, StorageError> {
        let s3 = self.s3.clone();
        let path = self.path(key);
        let result = self.block(async move {
            match s3.head(&path).await {
                Ok(meta) => Ok(Some(u64::try_from(meta.last_modified.timestamp_millis()).unwrap_or(0))),
                Err(object_store::Error::NotFound { .. }) => Ok(None),
                Err(e) => Err(e),
            }
        })?;
        result.map_err(|e| self.error("reading metadata of", key.as_str(), &e))
    }

    fn list(&self, prefix: &str) -> Result<Vec<Key>, StorageError> {
        // List the directory the prefix names up to its last '/', then keep the keys that start with it
        // (the same semantics as the local store; validating the directory part keeps the listing sane).
        let dir_part = prefix.rfind('/').map_or("", |i| &prefix[..i]);
        if !dir_part.is_empty() {
            Key::new(dir_part)?;
        }
        let s3 = self.s3.clone();
        let dir = self.dir_path(dir_part);
        let listed = self.block(async move {
            let dir = (!dir.as_ref().is_empty()).then_some(dir);
            s3.list(dir.as_ref()).map_ok(|meta| meta.location.to_string()).try_collect::<Vec<String>>().await
        })?;
        let listed = listed.map_err(|e| self.error("listing", prefix, &e))?;
        let strip = if self.config.prefix.is_empty() { String::new() } else { format!("{}/", self.config.prefix) };
        let mut keys: Vec<Key> = listed
            .iter()
            .filter_map(|location| location.strip_prefix(strip.as_str()))
            .filter(|rel| rel.starts_with(prefix))
            .filter_map(|rel| Key::new(rel).ok())
            .collect();
        keys.sort();
        Ok(keys)
    }

    fn delete(&self, key: &Key) -> Result<(), StorageError> {
        let s3 = self.s3.clone();
        let path = self.path(key);
        let result = self.block(async move {
            match s3.delete(&path).await {
                Ok(()) | Err(object_store::Error::NotFound { .. }) => Ok(()),
                Err(e) => Err(e),
            }
        })?;
        result.map_err(|e| self.error("removing", key.as_str(), &e))
    }

    fn is_shared(&self) -> bool {
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn store_urls_parse_and_bad_ones_say_why() {
        let c = S3Config::from_url("s3://gazeskin/prod/eu").unwrap();
        assert_eq!((c.bucket.as_str(), c.prefix.as_str()), ("gazeskin", "prod/eu"));
        assert_eq!(c.url(), "s3://gazeskin/prod/eu");
        let c = S3Config::from_url("s3://my.bucket-1/").unwrap();
        assert_eq!((c.bucket.as_str(), c.prefix.as_str(), c.url().as_str()), ("my.bucket-1", "", "s3://my.bucket-1"));
        for (url, why) in [
            ("gazeskin/prod", "does not begin with s3://"),
            ("s3://", "a bucket name is 3 to 63"),
            ("s3://ab", "a bucket name is 3 to 63"),
            ("s3://Upper/x", "a bucket name is 3 to 63"),
            ("s3://-bucket", "a bucket name is 3 to 63"),
            ("s3://bucket/a//b", "its prefix is not usable"),
            ("s3://bucket/../x", "its prefix is not usable"),
        ] {
            let e = S3Config::from_url(url).unwrap_err();
            assert_eq!(e.kind, StorageErrorKind::InvalidKey);
            assert!(e.message.contains(why) && e.message.contains("s3://BUCKET/PREFIX"), "{url}: {}", e.message);
        }
    }

    #[test]
    fn missing_credentials_are_named_before_any_request() {
        // Options only (no environment), so the test does not depend on this machine's AWS_* variables.
        let base = AmazonS3Builder::new();
        let e = check_credentials(&base).unwrap_err();
        assert!(e.message.contains("none are set") && e.message.contains("AWS_ACCESS_KEY_ID"), "{}", e.message);
        let half = AmazonS3Builder::new().with_access_key_id("k");
        let e = check_credentials(&half).unwrap_err();
        assert!(e.message.contains("AWS_SECRET_ACCESS_KEY is not"), "{}", e.message);
        check_credentials(&half.with_secret_access_key("s")).unwrap();
        // A public bucket read without signing needs none.
        check_credentials(&AmazonS3Builder::new().with_skip_signature(true)).unwrap();
    }
}
