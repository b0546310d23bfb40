//! Test support: a real S3 endpoint on loopback (moto's S3 server) and fresh buckets on it, for the tests
//! that run the storage conformance checks and several server replicas on [`S3Store`](super::s3::S3Store).
//!
//! One moto server per test process, started on first use on a free port (the OS picks it; the server
//! prints it). It lives as long as the process: it reads its stdin and exits when that pipe closes, so a
//! test binary that ends, however it ends, leaves no server behind. Production never calls this.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};

use super::s3::S3Config;

/// How to get moto, in the failure message of a test that needs it.
pub const INSTALL_HINT: &str = "install it with `pip install \"moto[server]\"` (`cargo xtask test` does this \
                                when `python3 -c \"import moto\"` fails)";

/// The moto server in Python: port 0 lets the OS choose a free port, printed on the first line; the server
/// stops when stdin reaches its end (the test process is gone).
const SERVER_PY: &str = "\
import sys
from moto.server import ThreadedMotoServer
server = ThreadedMotoServer(ip_address='127.0.0.1', port=0, verbose=False)
server.start()
print(server.get_host_and_port()[1], flush=True)
sys.stdin.read()
";

/// A running moto S3 server.
#[derive(Debug)]
pub struct Moto {
    port: u16,
    /// Held so that its stdin stays open while the process runs.
    _child: Child,
}

/// Starts `python` with [`SERVER_PY`] and reads its port.
fn start_with(python: &str) -> Result<Moto, String> {
    let probe = Command::new(python).args(["-c", "import moto.server"]).stderr(Stdio::null()).status();
    match probe {
        Ok(status) if status.success() => {}
        Ok(_) => return Err(format!("moto ({python} -m moto.server) is not installed; {INSTALL_HINT}")),
        Err(e) => return Err(format!("cannot run {python} ({e}): moto's S3 server needs python3; {INSTALL_HINT}")),
    }
    let mut child = Command::new(python)
        .args(["-c", SERVER_PY])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .map_err(|e| format!("cannot start moto's S3 server: {e}"))?;
    let stdout = child.stdout.take().ok_or("moto's S3 server has no stdout")?;
    let mut line = String::new();
    BufReader::new(stdout).read_line(&mut line).map_err(|e| format!("cannot read moto's port: {e}"))?;
    let port = line.trim().parse().map_err(|_| format!("moto printed {line:?} instead of its port; {INSTALL_HINT}"))?;
    Ok(Moto { port, _child: child })
}

impl Moto {
    /// The process's moto server, started on first use; an error that says how to install moto when it
    /// cannot start.
    pub fn shared() -> Result<&'static Moto, String> {
        static MOTO: std::sync::OnceLock<Result<Moto, String>> = std::sync::OnceLock::new();
        MOTO.get_or_init(|| start_with("python3")).as_ref().map_err(Clone::clone)
    }

    /// `http://127.0.0.1:PORT`.
    pub fn endpoint(&self) -> String {
        format!("http://127.0.0.1:{}", self.port)
    }

    /// Creates a bucket no other test uses (named after `name`, the process and a counter) and returns
    /// the store settings of `s3://BUCKET/PREFIX` on it with moto's test credentials.
    pub fn new_bucket(&self, name: &str, prefix: &str) -> Result<S3Config, String> {
        static N: AtomicU64 = AtomicU64::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let clean: String = name.chars().filter(|c| c.is_ascii_alphanumeric()).take(30).collect();
        let bucket = format!("t{}-{}-{n}", clean.to_ascii_lowercase(), std::process::id());
        self.create_bucket(&bucket)?;
        Ok(S3Config { bucket, prefix: prefix.to_owned(), options: self.options() })
    }

    /// The client settings that reach this server: its endpoint over plain HTTP, any credentials (moto
    /// checks none), a region.
    pub fn options(&self) -> Vec<(String, String)> {
        [
            ("aws_endpoint", self.endpoint()),
            ("aws_allow_http", "true".to_owned()),
            ("aws_access_key_id", "testing".to_owned()),
            ("aws_secret_access_key", "testing".to_owned()),
            ("aws_region", "us-east-1".to_owned()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v))
        .collect()
    }

    /// `PUT /BUCKET` as plain HTTP (object_store cannot create buckets; moto checks no signature).
    fn create_bucket(&self, bucket: &str) -> Result<(), String> {
        let mut stream = TcpStream::connect(("127.0.0.1", self.port))
            .map_err(|e| format!("cannot reach moto on {}: {e}", self.port))?;
        let request = format!(
            "PUT /{bucket} HTTP/1.1\r\nHost: 127.0.0.1:{}\r\nContent-Length: 0\r\nConnection: close\r\n\r\n",
            self.port
        );
        stream.write_all(request.as_bytes()).map_err(|e| format!("cannot create bucket {bucket}: {e}"))?;
        let mut response = String::new();
        stream.read_to_string(&mut response).map_err(|e| format!("cannot create bucket {bucket}: {e}"))?;
        let status = response.lines().next().unwrap_or_default();
        if status.split(' ').nth(1) == Some("200") {
            Ok(())
        } else {
            Err(format!("moto answered {status:?} to creating bucket {bucket}"))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn without_moto_the_error_says_how_to_install_it() {
        // A Python that cannot run stands for a machine without moto: the S3 tests fail with this, never skip.
        let e = start_with("python3-that-is-not-installed").unwrap_err();
        assert!(e.contains("cannot run python3-that-is-not-installed"), "{e}");
        assert!(e.contains("pip install \"moto[server]\"") && e.contains("cargo xtask test"), "{e}");
        // `false` runs and fails like a Python without the module.
        let e = start_with("false").unwrap_err();
        assert!(e.contains("moto (false -m moto.server) is not installed") && e.contains("pip install"), "{e}");
    }
}
