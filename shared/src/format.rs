//! The model file format: one self-describing MessagePack document (a map with field names).
//!
//! ```text
//! { "magic": "gazeskin-model", "format_version": 1, "model": SubjectModel }
//! ```
//!
//! Arrays of f32 are little-endian bytes in a MessagePack `bin` (4 bytes a value instead of MessagePack's 5);
//! shapes travel beside them. Decoding checks, in this order: that the bytes are a MessagePack map with the
//! magic, the format version, the structure (truncation, types, trailing bytes), then every shape and
//! number ([`SubjectModel::validate`]). Every failure is a [`FormatError`], never a panic.
//!
//! What a client downloads may carry arrays as [`Quantized`] 16-bit codes instead of f32 (the target's client
//! form, `crate::target`): each array (one column) has its own offset and step, so a value is within half a
//! step, `(max - min) / 65535 / 2`, of the f32 it was made from.

use serde::{Deserialize, Serialize};

use crate::error::{FormatError, FormatErrorKind, excerpt};
use crate::model::SubjectModel;

/// The magic value at the top of every model document.
pub const MODEL_MAGIC: &str = "gazeskin-model";

/// The format version this build writes and reads.
pub const MODEL_FORMAT_VERSION: u32 = 1;

/// Deepest nesting the decoder follows; the model needs 6, the default of rmp-serde is 1024.
const MAX_DEPTH: usize = 32;

/// Most characters of a wrong magic value an error quotes: the real ones have 14 to 16.
const MAX_QUOTED_MAGIC_CHARS: usize = 64;

/// Most characters of the decoder's own message an error quotes: serde quotes wrong strings whole.
const MAX_DETAIL_CHARS: usize = 300;

/// What kind of document: its magic, version and how to talk about it in messages.
#[derive(Clone, Copy, Debug)]
pub struct DocumentKind {
    /// The magic value.
    pub magic: &'static str,
    /// The format version this build writes and reads.
    pub version: u32,
    /// Other versions this build reads (through [`decode_document_version`]).
    pub also_reads: &'static [u32],
    /// What it is called in messages ("model", "target").
    pub noun: &'static str,
    /// Where such a document comes from, for hints.
    pub producer: &'static str,
}

/// Subject model documents.
pub const MODEL_DOCUMENT: DocumentKind = DocumentKind {
    magic: MODEL_MAGIC,
    version: MODEL_FORMAT_VERSION,
    also_reads: &[],
    noun: "model",
    producer: "a .gzm file written by `gazeskin fit`",
};

#[derive(Serialize)]
struct EnvelopeRef<'a, T> {
    magic: &'a str,
    format_version: u32,
    model: &'a T,
}

/// The first fields of a document. The writer puts `magic` and `format_version` first, so they are read
/// with the low-level decoder without decoding (or requiring) the rest of the document.
struct Header {
    magic: Option<String>,
    format_version: Option<u32>,
}

impl Header {
    fn read(bytes: &[u8]) -> Result<Header, String> {
        let mut rd = bytes;
        let n = rmp::decode::read_map_len(&mut rd).map_err(|e| format!("{e}"))?;
        let mut h = Header { magic: None, format_version: None };
        for _ in 0..n.min(2) {
            let (key, rest) = rmp::decode::read_str_from_slice(rd).map_err(|e| format!("{e}"))?;
            rd = rest;
            match key {
                "magic" => {
                    let (value, rest) = rmp::decode::read_str_from_slice(rd).map_err(|e| format!("{e}"))?;
                    h.magic = Some(value.to_string());
                    rd = rest;
                }
                "format_version" => {
                    h.format_version = Some(rmp::decode::read_int(&mut rd).map_err(|e| format!("{e}"))?);
                }
                _ => break,
            }
        }
        Ok(h)
    }
}

#[derive(Deserialize)]
struct Envelope<T> {
    #[allow(dead_code)]
    magic: String,
    #[allow(dead_code)]
    format_version: u32,
    model: T,
}

/// Encodes a model as a model document.
pub fn encode_model(model: &SubjectModel) -> Result<Vec<u8>, FormatError> {
    encode_document(&MODEL_DOCUMENT, model)
}

/// Decodes and validates a model document.
pub fn decode_model(bytes: &[u8]) -> Result<SubjectModel, FormatError> {
    let model: SubjectModel = decode_document(&MODEL_DOCUMENT, bytes)?;
    model.validate()?;
    Ok(model)
}

/// Encodes `value` as a document of `kind`: `{magic, format_version, model: value}`.
pub fn encode_document<T: Serialize>(kind: &DocumentKind, value: &T) -> Result<Vec<u8>, FormatError> {
    let env = EnvelopeRef { magic: kind.magic, format_version: kind.version, model: value };
    rmp_serde::to_vec_named(&env)
        .map_err(|e| FormatError::new(FormatErrorKind::Malformed, format!("cannot encode {}: {e}", kind.noun)))
}

/// Decodes a document of `kind`, checking magic, version and structure (not the value's own invariants).
pub fn decode_document<T: serde::de::DeserializeOwned>(kind: &DocumentKind, bytes: &[u8]) -> Result<T, FormatError> {
    let version = document_version(kind, bytes)?;
    if version != kind.version {
        return Err(unsupported(kind, version));
    }
    decode_body(kind, bytes)
}

/// Encodes `value` as a document of `kind` at format `version` (one of those it reads).
pub fn encode_document_version<T: Serialize>(
    kind: &DocumentKind,
    version: u32,
    value: &T,
) -> Result<Vec<u8>, FormatError> {
    encode_document(&DocumentKind { version, ..*kind }, value)
}

/// Decodes a document of `kind` whose format version, [`document_version`], is `version`, into the type of
/// that version.
pub fn decode_document_version<T: serde::de::DeserializeOwned>(
    kind: &DocumentKind,
    version: u32,
    bytes: &[u8],
) -> Result<T, FormatError> {
    if document_version(kind, bytes)? != version {
        return Err(FormatError::new(
            FormatErrorKind::Malformed,
            format!("{} document is not of format version {version}", kind.noun),
        ));
    }
    decode_body(kind, bytes)
}

fn unsupported(kind: &DocumentKind, v: u32) -> FormatError {
    let reads: Vec<String> =
        std::iter::once(kind.version).chain(kind.also_reads.iter().copied()).map(|v| v.to_string()).collect();
    FormatError::new(
        FormatErrorKind::UnsupportedVersion,
        format!(
            "{} format version {v} is not supported: this build reads version {}; rebuild it with this build or \
             upgrade the reader",
            kind.noun,
            reads.join(" and ")
        ),
    )
}

/// Checks that `bytes` are a document of `kind` (its magic) in a format version this build reads, and returns
/// that version; the body is not decoded.
pub fn document_version(kind: &DocumentKind, bytes: &[u8]) -> Result<u32, FormatError> {
    let (noun, producer, magic) = (kind.noun, kind.producer, kind.magic);
    if bytes.is_empty() {
        return Err(FormatError::new(
            FormatErrorKind::NotAModel,
            format!("{noun} document is empty; send the bytes of {producer}"),
        ));
    }
    let header = Header::read(bytes).map_err(|e| {
        FormatError::new(
            FormatErrorKind::NotAModel,
            format!(
                "not a gazeskin {noun}: the bytes are not a MessagePack map that starts with a \"magic\" field \
                 ({e}); send {producer}"
            ),
        )
    })?;
    match header.magic.as_deref() {
        Some(m) if m == magic => {}
        Some(other) => {
            let hint = if other == "gazeskin-capture" {
                "this is a capture set: fit a model from it with `gazeskin fit`".to_string()
            } else {
                format!("send {producer}")
            };
            return Err(FormatError::new(
                FormatErrorKind::NotAModel,
                format!(
                    "not a gazeskin {noun}: magic is {:?}, expected {magic:?}; {hint}",
                    excerpt(other, MAX_QUOTED_MAGIC_CHARS)
                ),
            ));
        }
        None => {
            return Err(FormatError::new(
                FormatErrorKind::NotAModel,
                format!("not a gazeskin {noun}: the map does not start with a \"magic\" field (expected {magic:?})"),
            ));
        }
    }
    match header.format_version {
        Some(v) if v == kind.version || kind.also_reads.contains(&v) => Ok(v),
        Some(v) => Err(unsupported(kind, v)),
        None => Err(FormatError::new(
            FormatErrorKind::Malformed,
            format!("{noun} document has no \"format_version\" field; it is not {producer}"),
        )),
    }
}

/// Decodes the body of a document whose header [`document_version`] accepted.
fn decode_body<T: serde::de::DeserializeOwned>(kind: &DocumentKind, bytes: &[u8]) -> Result<T, FormatError> {
    let noun = kind.noun;
    let env: Envelope<T> = decode_all(bytes).map_err(|e| {
        let what = match e {
            DecodeFailure::Truncated(_) => "ends early (truncated)",
            DecodeFailure::Trailing(_) => "has bytes after its end",
            DecodeFailure::Other(_) => "is corrupt",
        };
        FormatError::new(
            FormatErrorKind::Malformed,
            format!("{noun} document {what}: {}; download or export it again", excerpt(e.detail(), MAX_DETAIL_CHARS)),
        )
    })?;
    Ok(env.model)
}

enum DecodeFailure {
    Truncated(String),
    Trailing(String),
    Other(String),
}

impl DecodeFailure {
    fn detail(&self) -> &str {
        match self {
            DecodeFailure::Truncated(s) | DecodeFailure::Trailing(s) | DecodeFailure::Other(s) => s,
        }
    }
}

/// Decodes exactly one MessagePack value from `bytes` into `T`, with a depth limit.
fn decode_all<'de, T: Deserialize<'de>>(bytes: &'de [u8]) -> Result<T, DecodeFailure> {
    let mut de = rmp_serde::Deserializer::new(std::io::Cursor::new(bytes));
    de.set_max_depth(MAX_DEPTH);
    let value = T::deserialize(&mut de).map_err(|e| {
        let truncated = matches!(
            &e,
            rmp_serde::decode::Error::InvalidMarkerRead(io) | rmp_serde::decode::Error::InvalidDataRead(io)
                if io.kind() == std::io::ErrorKind::UnexpectedEof
        );
        if truncated { DecodeFailure::Truncated(e.to_string()) } else { DecodeFailure::Other(e.to_string()) }
    })?;
    let used = de.position();
    if used != bytes.len() as u64 {
        return Err(DecodeFailure::Trailing(format!("{} bytes after byte {used}", bytes.len() as u64 - used)));
    }
    Ok(value)
}

/// What a model document costs, and what storing its f32 arrays as f16 would save.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SizeReport {
    /// Bytes of the encoded document.
    pub encoded_bytes: usize,
    /// Bytes of f32 payload in it (matrices and vectors).
    pub f32_payload_bytes: usize,
}

impl SizeReport {
    /// Bytes f16 storage would save (half the f32 payload).
    pub fn f16_saving_bytes(&self) -> usize {
        self.f32_payload_bytes / 2
    }
}

/// Sizes of `model` encoded as a document.
pub fn size_report(model: &SubjectModel) -> Result<SizeReport, FormatError> {
    let encoded_bytes = encode_model(model)?.len();
    let mut floats = model.skin.rest_u.len() + model.skin.rest_x_mm.len() + model.skin.atlas_uv.len();
    floats += model.aperture.eyes.iter().map(|m| m.data.len()).sum::<usize>();
    floats += model.reduced.u0.len() + model.reduced.u.data.len() + model.reduced.w.data.len();
    if let Some(full) = &model.full {
        floats += full.lids.l0.len() + full.lids.l.data.len();
        floats += full.skin_motion.u_c.len() + full.skin_motion.m.data.len();
        floats += full.skull.positions_mm.len();
    }
    Ok(SizeReport { encoded_bytes, f32_payload_bytes: 4 * floats })
}

/// Most code value of a [`Quantized`] array.
const QUANTIZED_MAX_CODE: f32 = u16::MAX as f32;

/// An f32 array (one column) as 16-bit codes: value `i` is `min + code_i * step`, within `step / 2` of the
/// f32 it was made from (`step = (max - min) / 65535`; 0 for a constant array, which is then exact). The
/// codes travel as two byte planes in one MessagePack `bin`, every high byte first, then every low byte:
/// neighbouring values share high bytes, which the transport's brotli then finds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quantized {
    /// The smallest value.
    pub min: f32,
    /// The value of one code step.
    pub step: f32,
    /// The codes' byte planes (`2 n` bytes).
    #[serde(with = "serde_bytes")]
    pub planes: Vec<u8>,
}

impl Quantized {
    /// Quantizes finite `values`.
    pub fn from_f32(values: &[f32]) -> Quantized {
        let (min, max) = values.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
        let (min, step) = if values.is_empty() { (0.0, 0.0) } else { (min, (max - min) / QUANTIZED_MAX_CODE) };
        let code =
            |v: f32| if step > 0.0 { ((v - min) / step).round().clamp(0.0, QUANTIZED_MAX_CODE) as u16 } else { 0 };
        let codes: Vec<u16> = values.iter().map(|&v| code(v)).collect();
        let mut planes: Vec<u8> = codes.iter().map(|c| (c >> 8) as u8).collect();
        planes.extend(codes.iter().map(|&c| c as u8));
        Quantized { min, step, planes }
    }

    /// Number of values.
    pub fn len(&self) -> usize {
        self.planes.len() / 2
    }

    /// True when it holds no value.
    pub fn is_empty(&self) -> bool {
        self.planes.is_empty()
    }

    /// The largest error of a value against the f32 it was made from: half a step.
    pub fn max_error(&self) -> f32 {
        self.step / 2.0
    }

    /// The values, or why they cannot be read (`what` names the field in the message): an odd byte count,
    /// a length other than `expect_len`, a non-finite or negative step.
    pub fn try_to_f32(&self, what: &str, expect_len: usize) -> Result<Vec<f32>, FormatError> {
        if !self.planes.len().is_multiple_of(2) || self.len() != expect_len {
            return Err(FormatError::new(
                FormatErrorKind::Shape,
                format!("{what}: {} code bytes, expected {} (2 per value)", self.planes.len(), 2 * expect_len),
            ));
        }
        let top = self.min + QUANTIZED_MAX_CODE * self.step;
        if !(self.min.is_finite() && self.step.is_finite() && self.step >= 0.0 && top.is_finite()) {
            return Err(FormatError::new(
                FormatErrorKind::NonFinite,
                format!("{what}: offset {} and step {} must be finite, the step not negative", self.min, self.step),
            ));
        }
        let (hi, lo) = self.planes.split_at(expect_len);
        Ok(hi.iter().zip(lo).map(|(&h, &l)| self.min + f32::from(u16::from_be_bytes([h, l])) * self.step).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic;

    fn sample() -> SubjectModel {
        synthetic::model(60, 4, 19, 7)
    }

    /// Encodes `doc` (any serializable envelope) by hand and checks that decoding fails with `kind` and a
    /// message containing `needle`.
    fn check_rejected(bytes: &[u8], kind: FormatErrorKind, needle: &str) {
        match decode_model(bytes) {
            Ok(_) => panic!("decoded a bad document (expected {kind:?}: {needle})"),
            Err(e) => {
                assert_eq!(e.kind(), kind, "{e}");
                assert!(e.message().contains(needle), "message {:?} lacks {needle:?}", e.message());
            }
        }
    }

    fn encode_with(magic: &str, version: u32, model: &SubjectModel) -> Vec<u8> {
        rmp_serde::to_vec_named(&EnvelopeRef { magic, format_version: version, model }).unwrap()
    }

    #[test]
    fn round_trip_is_exact() {
        let m = sample();
        let bytes = encode_model(&m).unwrap();
        assert_eq!(decode_model(&bytes).unwrap(), m);
        let reduced = m.to_reduced();
        assert_eq!(decode_model(&encode_model(&reduced).unwrap()).unwrap(), reduced);
    }

    #[test]
    fn document_is_self_describing() {
        // A generic MessagePack reader sees a map with named fields.
        #[derive(Deserialize)]
        struct Doc {
            magic: String,
            format_version: u32,
            model: Model,
        }
        #[derive(Deserialize)]
        struct Model {
            reduced: Reduced,
        }
        #[derive(Deserialize)]
        struct Reduced {
            w: Shape,
        }
        #[derive(Deserialize)]
        struct Shape {
            rows: u32,
            cols: u32,
        }
        let bytes = encode_model(&sample()).unwrap();
        let v: Doc = rmp_serde::from_slice(&bytes).unwrap();
        assert_eq!(v.magic, MODEL_MAGIC);
        assert_eq!(v.format_version, MODEL_FORMAT_VERSION);
        assert_eq!((v.model.reduced.w.rows, v.model.reduced.w.cols), (4, 16));
    }

    #[test]
    fn wrong_magic_and_other_formats_are_not_models() {
        let m = sample();
        check_rejected(&encode_with("gazeskin-capture", 1, &m), FormatErrorKind::NotAModel, "capture set");
        check_rejected(&encode_with("hello", 1, &m), FormatErrorKind::NotAModel, "magic is \"hello\"");
        check_rejected(b"", FormatErrorKind::NotAModel, "empty");
        check_rejected(b"{\"magic\": 1}", FormatErrorKind::NotAModel, "not a MessagePack map");
        check_rejected(&rmp_serde::to_vec(&[1, 2, 3]).unwrap(), FormatErrorKind::NotAModel, "MessagePack map");
        let no_magic = rmp_serde::to_vec_named(&serde_json::json!({ "format_version": 1 })).unwrap();
        check_rejected(&no_magic, FormatErrorKind::NotAModel, "does not start with a \"magic\" field");
    }

    #[test]
    fn unknown_version_is_rejected_before_the_body() {
        let m = sample();
        check_rejected(&encode_with(MODEL_MAGIC, 2, &m), FormatErrorKind::UnsupportedVersion, "version 2");
        // A future version may change the body entirely; the version is still reported, not a shape error.
        let future = rmp_serde::to_vec_named(&serde_json::json!({
            "magic": MODEL_MAGIC, "format_version": 9, "model": "something else"
        }))
        .unwrap();
        check_rejected(&future, FormatErrorKind::UnsupportedVersion, "version 9");
        let mut layout = m.clone();
        layout.gaze_layout_version = 3;
        check_rejected(&encode_model(&layout).unwrap(), FormatErrorKind::UnsupportedVersion, "gaze_layout_version");
    }

    #[test]
    fn truncated_documents_are_rejected_at_every_length() {
        let bytes = encode_model(&sample().to_reduced()).unwrap();
        // Every prefix must fail cleanly; sample the lengths to keep the test quick.
        for len in (1..bytes.len()).step_by(97).chain([bytes.len() - 1]) {
            let e = decode_model(&bytes[..len]).unwrap_err();
            assert!(matches!(e.kind(), FormatErrorKind::Malformed | FormatErrorKind::NotAModel), "len {len}: {e}");
        }
        check_rejected(&bytes[..bytes.len() - 1], FormatErrorKind::Malformed, "truncated");
    }

    #[test]
    fn trailing_and_corrupt_bytes_are_rejected() {
        let mut bytes = encode_model(&sample()).unwrap();
        bytes.push(0xc0);
        check_rejected(&bytes, FormatErrorKind::Malformed, "bytes after its end");
        // Flip bytes all over the document: any outcome but a panic is fine, and a success must be valid.
        let good = encode_model(&sample().to_reduced()).unwrap();
        for i in (0..good.len()).step_by(13) {
            let mut bad = good.clone();
            bad[i] ^= 0xa5;
            if let Ok(m) = decode_model(&bad) {
                m.validate().unwrap();
            }
        }
        // Deep nesting and a declared huge array fail cleanly.
        check_rejected(&[0x91; 4096], FormatErrorKind::NotAModel, "");
        check_rejected(&[0xdd, 0xff, 0xff, 0xff, 0xff], FormatErrorKind::NotAModel, "");
    }

    #[test]
    fn wrong_shapes_are_rejected_with_the_field_named() {
        let m = sample();
        let mut a = m.clone();
        a.reduced.u0.pop();
        check_rejected(&encode_model(&a).unwrap(), FormatErrorKind::Shape, "reduced.u0");
        let mut b = m.clone();
        b.reduced.w.cols = 15;
        check_rejected(&encode_model(&b).unwrap(), FormatErrorKind::Shape, "reduced.w");
        let mut c = m.clone();
        c.reduced.u.data.truncate(10);
        check_rejected(&encode_model(&c).unwrap(), FormatErrorKind::Shape, "reduced.u");
        let mut d = m.clone();
        d.skin.triangles[4] = 1_000_000;
        check_rejected(&encode_model(&d).unwrap(), FormatErrorKind::OutOfRange, "skin.triangles");
        let mut e = m.clone();
        e.full.as_mut().unwrap().skin_motion.m.cols += 1;
        check_rejected(&encode_model(&e).unwrap(), FormatErrorKind::Shape, "full.skin_motion.m");
        let mut f = m.clone();
        f.skin.n_vertices = 0;
        check_rejected(&encode_model(&f).unwrap(), FormatErrorKind::OutOfRange, "skin.n_vertices");
        // A bin whose length is not a multiple of 4 cannot be f32s.
        // Patch the bin16 of u0 in place: one byte shorter, the document otherwise intact.
        let bytes = encode_model(&m.to_reduced()).unwrap();
        let at = bytes.windows(4).position(|w| w == b"\xa2u0\xc5").expect("u0 is a bin16") + 3;
        let len = u16::from_be_bytes([bytes[at + 1], bytes[at + 2]]);
        let mut patched = bytes[..at + 1].to_vec();
        patched.extend((len - 1).to_be_bytes());
        patched.extend(&bytes[at + 3..at + 3 + len as usize - 1]);
        patched.extend(&bytes[at + 3 + len as usize..]);
        check_rejected(&patched, FormatErrorKind::Malformed, "not a multiple of 4");
    }

    #[test]
    fn non_finite_numbers_are_rejected() {
        let m = sample();
        for (path, set) in [
            ("reduced.u", Box::new(|m: &mut SubjectModel| m.reduced.u.data[3] = f32::NAN) as Box<dyn Fn(&mut _)>),
            ("reduced.w", Box::new(|m: &mut SubjectModel| m.reduced.w.data[0] = f32::INFINITY)),
            ("skin.rest_x_mm", Box::new(|m: &mut SubjectModel| m.skin.rest_x_mm[5] = f32::NEG_INFINITY)),
            ("aperture.eyes[1]", Box::new(|m: &mut SubjectModel| m.aperture.eyes[1].data[2] = f32::NAN)),
            ("full.lids.l", Box::new(|m: &mut SubjectModel| m.full.as_mut().unwrap().lids.l.data[1] = f32::NAN)),
        ] {
            let mut bad = m.clone();
            set(&mut bad);
            check_rejected(&encode_model(&bad).unwrap(), FormatErrorKind::NonFinite, path);
        }
    }

    #[test]
    fn size_report_counts_f32_payload() {
        let m = sample().to_reduced();
        let s = size_report(&m).unwrap();
        assert!(s.f32_payload_bytes < s.encoded_bytes);
        // Framing (names, shapes, triangles) is small next to the payload for a real-sized model.
        let big = synthetic::model(1000, 6, 19, 1).to_reduced();
        let sb = size_report(&big).unwrap();
        assert!(sb.encoded_bytes - sb.f32_payload_bytes < sb.encoded_bytes / 2, "{sb:?}");
        assert_eq!(sb.f16_saving_bytes(), sb.f32_payload_bytes / 2);
    }

    #[test]
    fn quantized_values_are_within_half_a_step() {
        let values: Vec<f32> = (0..1000).map(|i| ((i as f32) * 0.37).sin() * 40.0 - 3.0).collect();
        let q = Quantized::from_f32(&values);
        let back = q.try_to_f32("x", values.len()).unwrap();
        // f32 rounding of min + code * step adds a few ulps of the range (80) on top of half a step.
        let bound = q.max_error() + 80.0 * f32::EPSILON * 4.0;
        for (a, b) in values.iter().zip(&back) {
            assert!((a - b).abs() <= bound, "{a} {b} {bound}");
        }
        assert!(q.max_error() < 80.0 / 65535.0);
        let constant = Quantized::from_f32(&[2.5; 7]);
        assert_eq!(constant.try_to_f32("c", 7).unwrap(), vec![2.5; 7]);
        assert_eq!(Quantized::from_f32(&[]).try_to_f32("e", 0).unwrap(), Vec::<f32>::new());
    }

    #[test]
    fn bad_quantized_arrays_are_refused_with_the_field_named() {
        let q = Quantized::from_f32(&[1.0, 2.0, 3.0]);
        assert_eq!(q.try_to_f32("f", 4).unwrap_err().kind(), FormatErrorKind::Shape);
        let mut odd = q.clone();
        odd.planes.pop();
        assert!(odd.try_to_f32("f", 3).unwrap_err().message().contains("f: 5 code bytes"));
        for (min, step) in [(f32::NAN, 1.0), (0.0, -1.0), (0.0, f32::INFINITY), (f32::MAX, f32::MAX)] {
            let bad = Quantized { min, step, ..q.clone() };
            assert_eq!(bad.try_to_f32("g", 3).unwrap_err().kind(), FormatErrorKind::NonFinite, "{min} {step}");
        }
    }
}
