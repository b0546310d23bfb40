//! JSON bodies for the errors hyper answers by itself, before a request reaches the application: 400 for a
//! request it cannot parse, 414 for a URI over 64 KiB, 431 for headers over its read buffer (about 400 KiB)
//! or over 100 headers.
//!
//! hyper writes these as a bare head (`connection: close`, `content-length: 0`) and closes the connection.
//! [`rewrite`] recognises such a head among a connection's writes and returns the JSON answer to send in its
//! place. **No false positive:** every error answer of the application carries a JSON body (the
//! `json_errors` layer), so no answer of the application has that head.

use serde_json::json;

/// The statuses hyper answers by itself, with the code, message and hint of their JSON bodies.
const BARE_ERRORS: [(&str, &str, &str, &str); 3] = [
    ("400", "bad_request", "the request is not valid HTTP/1.1", "send a well-formed HTTP/1.1 request"),
    (
        "414",
        "uri_too_long",
        "the request URI is longer than the server reads (64 KiB)",
        "shorten the URL; uploads go in the body",
    ),
    (
        "431",
        "headers_too_large",
        "the request headers are larger than the server reads",
        "send at most 100 headers, together well under 400 KiB",
    ),
];

/// The JSON answer to write instead of `head`, when `head` is one of hyper's bare error answers.
pub(super) fn rewrite(head: &[u8]) -> Option<Vec<u8>> {
    if !head.starts_with(b"HTTP/1.1 4") || !head.ends_with(b"\r\n\r\n") || head.len() > 512 {
        return None;
    }
    let text = std::str::from_utf8(head).ok()?.to_ascii_lowercase();
    if !text.contains("\r\ncontent-length: 0\r\n") || !text.contains("\r\nconnection: close\r\n") {
        return None;
    }
    let status_line = text.lines().next()?;
    let status = status_line.split(' ').nth(1)?;
    let (_, code, message, hint) = BARE_ERRORS.iter().find(|(s, ..)| *s == status)?;
    let body = json!({ "error": { "code": code, "message": message, "hint": hint } }).to_string();
    // The status line as hyper wrote it (its case), then the JSON body's headers.
    let status_line = std::str::from_utf8(&head[..status_line.len()]).ok()?;
    let answer = format!(
        "{status_line}\r\ncontent-type: application/json\r\ncontent-length: {}\r\nconnection: close\r\n\r\n{body}",
        body.len()
    );
    Some(answer.into_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_hypers_bare_error_heads_are_rewritten() {
        let bare = b"HTTP/1.1 431 Request Header Fields Too Large\r\nconnection: close\r\ncontent-length: 0\r\ndate: Thu, 17 Dec 2026 21:05:57 GMT\r\n\r\n";
        let answer = String::from_utf8(rewrite(bare).unwrap()).unwrap();
        assert!(answer.starts_with("HTTP/1.1 431 Request Header Fields Too Large\r\n"), "{answer}");
        let (head, body) = answer.split_once("\r\n\r\n").unwrap();
        assert!(head.contains(&format!("content-length: {}", body.len())), "{answer}");
        let body: serde_json::Value = serde_json::from_str(body).unwrap();
        assert_eq!(body["error"]["code"], "headers_too_large");
        // The application's own answers: a JSON error, and a bare 404 of a HEAD request on a keep-alive connection.
        let json = b"HTTP/1.1 400 Bad Request\r\ncontent-type: application/json\r\ncontent-length: 80\r\n\r\n";
        assert!(rewrite(json).is_none());
        let head = b"HTTP/1.1 404 Not Found\r\ncontent-length: 0\r\ndate: Thu, 17 Dec 2026 21:05:57 GMT\r\n\r\n";
        assert!(rewrite(head).is_none());
    }
}
