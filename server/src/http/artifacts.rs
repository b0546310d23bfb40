//! Serving immutable artifacts: strong ETags from content hashes, 304 on If-None-Match, precompressed gzip and
//! brotli variants chosen by Accept-Encoding, and single byte ranges.

use axum::body::Body;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};

use crate::store::{BlobRef, Encoding};

use super::cache::Cache;

use super::error::{AppError, json_error};

/// How long clients may cache a response.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Caching {
    /// Content-addressed URL: cache for a year, never revalidate.
    Immutable,
    /// A name whose content can change (a subject's current model): revalidate every time (cheap: 304).
    Revalidate,
}

/// The encodings the client accepts, best first among those the blob has.
fn choose_encoding(headers: &HeaderMap, blob: &BlobRef) -> Encoding {
    let accept = headers.get(header::ACCEPT_ENCODING).and_then(|v| v.to_str().ok()).unwrap_or("");
    let accepts = |name: &str| {
        accept.split(',').any(|part| {
            let mut it = part.split(';');
            let coding = it.next().unwrap_or("").trim();
            coding.eq_ignore_ascii_case(name) && !refused(it)
        })
    };
    for enc in [Encoding::Brotli, Encoding::Gzip] {
        if blob.encodings.contains(&enc) && enc.header_value().is_some_and(accepts) {
            return enc;
        }
    }
    Encoding::Identity
}

/// True when the parameters of an Accept-Encoding element give it weight 0 (RFC 9110 12.4.2: the `q`
/// parameter's name is case-insensitive, and `0`, `0.` and `0.000` are all zero). A weight that is not a
/// number in (0, 1] also refuses: the identity encoding is always a safe answer.
fn refused<'a>(mut params: impl Iterator<Item = &'a str>) -> bool {
    params.any(|p| {
        let Some((name, value)) = p.split_once('=') else { return false };
        name.trim().eq_ignore_ascii_case("q") && !value.trim().parse::<f32>().is_ok_and(|q| q > 0.0 && q <= 1.0)
    })
}

/// The strong ETag of one representation of a blob.
fn etag(blob: &BlobRef, enc: Encoding) -> String {
    format!("\"{}{}\"", blob.hash, enc.suffix())
}

/// True when If-None-Match names `tag` (or `*`).
fn not_modified(headers: &HeaderMap, tag: &str) -> bool {
    headers
        .get_all(header::IF_NONE_MATCH)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .map(|t| t.trim().trim_start_matches("W/"))
        .any(|t| t == tag || t == "*")
}

/// A parsed single `Range: bytes=...` header against a body of `len` bytes.
enum RangeRequest {
    /// No usable Range header: send everything.
    Full,
    /// Send `start..=end`.
    Partial(u64, u64),
    /// 416.
    Unsatisfiable,
}

fn parse_range(headers: &HeaderMap, len: u64) -> RangeRequest {
    let Some(spec) = headers.get(header::RANGE).and_then(|v| v.to_str().ok()) else {
        return RangeRequest::Full;
    };
    let Some(spec) = spec.trim().strip_prefix("bytes=") else {
        return RangeRequest::Full;
    };
    if spec.contains(',') {
        // Multiple ranges: answering with the whole body is allowed (RFC 9110, 14.2).
        return RangeRequest::Full;
    }
    let Some((a, b)) = spec.split_once('-') else {
        return RangeRequest::Full;
    };
    let (a, b) = (a.trim(), b.trim());
    let range = match (a.parse::<u64>(), b.parse::<u64>()) {
        (Ok(start), Ok(end)) if start <= end => Some((start, end.min(len.saturating_sub(1)))),
        (Ok(start), Err(_)) if b.is_empty() => Some((start, len.saturating_sub(1))),
        (Err(_), Ok(suffix)) if a.is_empty() && suffix > 0 => Some((len.saturating_sub(suffix), len.saturating_sub(1))),
        _ => return RangeRequest::Full,
    };
    match range {
        Some((start, end)) if start < len && start <= end => RangeRequest::Partial(start, end),
        _ => RangeRequest::Unsatisfiable,
    }
}

/// Answers a GET or HEAD for `blob` with the caching policy, conditional and range handling.
pub async fn serve_blob(
    cache: &Cache,
    blob: &BlobRef,
    headers: &HeaderMap,
    caching: Caching,
) -> Result<Response, AppError> {
    let enc = choose_encoding(headers, blob);
    let tag = etag(blob, enc);
    let cache_control = match caching {
        Caching::Immutable => "public, max-age=31536000, immutable",
        Caching::Revalidate => "no-cache",
    };
    let common = |h: &mut HeaderMap| {
        if let Ok(v) = HeaderValue::from_str(&tag) {
            h.insert(header::ETAG, v);
        }
        h.insert(header::CACHE_CONTROL, HeaderValue::from_static(cache_control));
        h.insert(header::VARY, HeaderValue::from_static("accept-encoding"));
    };
    if not_modified(headers, &tag) {
        let mut r = StatusCode::NOT_MODIFIED.into_response();
        common(r.headers_mut());
        return Ok(r);
    }
    let bytes = cache.blob(blob, enc).await?;
    let len = bytes.len() as u64;
    let (status, body, range) = match parse_range(headers, len) {
        RangeRequest::Full => (StatusCode::OK, bytes, None),
        RangeRequest::Partial(start, end) => {
            (StatusCode::PARTIAL_CONTENT, bytes.slice(start as usize..=end as usize), Some((start, end)))
        }
        RangeRequest::Unsatisfiable => {
            let mut r = json_error(
                StatusCode::RANGE_NOT_SATISFIABLE,
                "range_not_satisfiable",
                &format!("the requested range is outside the {len} bytes of this representation"),
                "ask for bytes=0- or leave out the Range header",
            );
            if let Ok(v) = HeaderValue::from_str(&format!("bytes */{len}")) {
                r.headers_mut().insert(header::CONTENT_RANGE, v);
            }
            return Ok(r);
        }
    };
    let mut r = Response::new(Body::from(body));
    *r.status_mut() = status;
    let h = r.headers_mut();
    common(h);
    if let Ok(v) = HeaderValue::from_str(&blob.media_type) {
        h.insert(header::CONTENT_TYPE, v);
    }
    if let Some(e) = enc.header_value() {
        h.insert(header::CONTENT_ENCODING, HeaderValue::from_static(e));
    }
    h.insert(header::ACCEPT_RANGES, HeaderValue::from_static("bytes"));
    if let Some((start, end)) = range
        && let Ok(v) = HeaderValue::from_str(&format!("bytes {start}-{end}/{len}"))
    {
        h.insert(header::CONTENT_RANGE, v);
    }
    Ok(r)
}
