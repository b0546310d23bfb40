//! Fuzz tests of the parsers in `shared` that take untrusted bytes: the model and target documents, the
//! keyframe JSON, the eye-tracker CSV/TSV and the Live Link Face CSV. Each gets random bytes and mutations
//! of a valid document (`fuzz_support`), for a fixed number of cases from a fixed seed, and must return `Ok`
//! or an error with a bounded message, without panicking and without a giant allocation. The long runs are
//! the cargo-fuzz targets in `fuzz/`.

#[path = "fuzz_support/mod.rs"]
mod fuzz_support;

use fuzz_support::{check_parser, config, default_alloc_limit, hostile, write_seed};
use gazeskin_shared::anim::{LiveLinkOptions, TrackerOptions, parse_keyframes, parse_live_link_csv, parse_tracker};
use gazeskin_shared::target::{decode_target, encode_client_target, encode_target};
use gazeskin_shared::{decode_model, encode_model, synthetic};
use proptest::prelude::*;

/// Cases per parser and CI run (the whole file takes about 5 s in release on the project's 2-core machine).
const CASES: u32 = 20_000;

fn model_document() -> Vec<u8> {
    // 12 vertices, 3 components, 4 control points: every field of the full model in a few KiB.
    encode_model(&synthetic::model(12, 3, 4, 7)).expect("the synthetic model encodes")
}

fn target_document() -> Vec<u8> {
    encode_target(&synthetic::target(3, 2).0).expect("the synthetic target encodes")
}

/// The same target in the client form (format version 2: quantized columns).
fn client_target_document() -> Vec<u8> {
    encode_client_target(&synthetic::target(3, 2).0).expect("the synthetic target's client form encodes")
}

/// The keyframe sample of `keyframes.rs`'s module documentation: every interpolation and channel family.
const KEYFRAMES: &str = r#"{
  "format": "gazeskin-keyframes", "version": 1, "loop": false, "duration_s": 4.0,
  "channels": {
    "eyes.horizontal_deg": [
      { "t_s": 0.0, "value": 0.0, "interp": "cubic" },
      { "t_s": 1.0, "value": 20.0, "interp": "linear" },
      { "t_s": 2.5, "value": -10.0, "interp": "cubic", "slope_per_s": 0.0 }
    ],
    "closing": [{ "t_s": 0.0, "value": 1.0, "interp": "step" }, { "t_s": 3.0, "value": 0.0 }],
    "au.AU1": [{ "t_s": 0.0, "value": 0.5 }],
    "head.yaw_deg": [{ "t_s": 0.0, "value": 0.0 }, { "t_s": 4.0, "value": 15.0 }]
  }
}"#;

/// The first `n_rows` samples of a real recording (with its comment lines: the screen geometry is one).
fn lund_head(n_rows: usize) -> String {
    let text = gazeskin_test_data::read_to_string("gaze/lund2013/UH21_img_Rome_labelled_RA.csv");
    let n_comments = text.lines().take_while(|l| l.starts_with('#')).count();
    text.lines().take(n_comments + 1 + n_rows).map(|l| format!("{l}\n")).collect()
}

/// The first `n_rows` frames of a real Live Link Face take.
fn live_link_head(n_rows: usize) -> String {
    let text = gazeskin_test_data::read_to_string("capture/livelink-jmtechart/MySlate_3_Jason_Millers_iPhone.csv");
    text.lines().take(1 + n_rows).map(|l| format!("{l}\n")).collect()
}

/// The text parsers take `&str`: invalid UTF-8 becomes replacement characters, as an HTTP layer would.
fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

fn check_model(bytes: &[u8]) {
    check_parser("decode_model", bytes, default_alloc_limit(bytes), decode_model);
}

fn check_target(bytes: &[u8]) {
    check_parser("decode_target", bytes, default_alloc_limit(bytes), decode_target);
}

fn check_keyframes(bytes: &[u8]) {
    check_parser("parse_keyframes", bytes, default_alloc_limit(bytes), |b| parse_keyframes(&text(b)));
}

fn check_tracker(bytes: &[u8]) {
    check_parser("parse_tracker", bytes, default_alloc_limit(bytes), |b| {
        parse_tracker(&text(b), &TrackerOptions::default())
    });
}

fn check_live_link(bytes: &[u8]) {
    check_parser("parse_live_link_csv", bytes, default_alloc_limit(bytes), |b| {
        parse_live_link_csv(&text(b), &LiveLinkOptions::default())
    });
}

#[test]
fn seeds_are_valid_documents() {
    // The mutations start from documents that parse, so they probe the checks behind the syntax.
    let seeds = [
        ("decode_model", "model.gzm", model_document()),
        ("decode_target", "target.gzt", target_document()),
        ("decode_target", "client.gzt", client_target_document()),
        ("keyframes", "clip.json", KEYFRAMES.as_bytes().to_vec()),
        ("tracker", "lund.csv", lund_head(40).into_bytes()),
        ("tracker", "lund.tsv", lund_head(40).replace(',', "\t").into_bytes()),
        ("live_link", "take.csv", live_link_head(20).into_bytes()),
    ];
    for (target, name, bytes) in &seeds {
        write_seed(target, name, bytes);
    }
    decode_model(&seeds[0].2).unwrap();
    decode_target(&seeds[1].2).unwrap();
    decode_target(&seeds[2].2).unwrap();
    parse_keyframes(KEYFRAMES).unwrap();
    for seed in &seeds[4..6] {
        parse_tracker(&text(&seed.2), &TrackerOptions::default()).unwrap();
    }
    parse_live_link_csv(&text(&seeds[6].2), &LiveLinkOptions::default()).unwrap();
}

proptest! {
    #![proptest_config(config(CASES))]

    #[test]
    fn model_documents(bytes in hostile(model_document())) {
        check_model(&bytes);
    }

    #[test]
    fn target_documents(bytes in hostile(target_document())) {
        check_target(&bytes);
    }

    #[test]
    fn client_target_documents(bytes in hostile(client_target_document())) {
        check_target(&bytes);
    }

    #[test]
    fn keyframe_json(bytes in hostile(KEYFRAMES.as_bytes().to_vec())) {
        check_keyframes(&bytes);
    }

    #[test]
    fn tracker_csv(bytes in hostile(lund_head(40).into_bytes())) {
        check_tracker(&bytes);
    }

    #[test]
    fn tracker_tsv(bytes in hostile(lund_head(40).replace(',', "\t").into_bytes())) {
        check_tracker(&bytes);
    }

    #[test]
    fn live_link_csv(bytes in hostile(live_link_head(20).into_bytes())) {
        check_live_link(&bytes);
    }
}

/// A MessagePack map `{"magic": magic, "format_version": 1, "model": model}` written field by field.
fn envelope<T: serde::Serialize>(magic: &str, model: &T) -> Vec<u8> {
    #[derive(serde::Serialize)]
    struct Envelope<'a, T> {
        magic: &'a str,
        format_version: u32,
        model: &'a T,
    }
    rmp_serde::to_vec_named(&Envelope { magic, format_version: 1, model }).unwrap()
}

/// A kilobyte-long magic value (1e5 characters) came back whole in the error of `decode_model` and
/// `decode_target`: a 100 KB message from a 100 KB request. Regression test: the message quotes 64 characters.
#[test]
fn a_long_magic_is_quoted_in_part() {
    let long = "x".repeat(100_000);
    for message in [
        check_parser("decode_model", &envelope(&long, &0), 1 << 20, decode_model),
        check_parser("decode_target", &envelope(&long, &0), 1 << 20, decode_target),
    ] {
        let message = message.expect("a wrong magic is refused");
        assert!(message.contains("(99936 more characters)"), "{message}");
    }
}

/// A document whose `model` is a long string instead of a map: the decoder's own message quotes the string
/// whole (serde's "invalid type: string ..."). Regression test: the detail is cut to 300 characters.
#[test]
fn a_long_string_in_place_of_the_model_is_quoted_in_part() {
    let long = "y".repeat(100_000);
    let model = envelope(gazeskin_shared::MODEL_MAGIC, &long);
    let target = envelope(gazeskin_shared::target::TARGET_DOCUMENT.magic, &long);
    for message in [
        check_parser("decode_model", &model, 1 << 20, decode_model),
        check_parser("decode_target", &target, 1 << 20, decode_target),
    ] {
        let message = message.expect("a string is not a model");
        assert!(message.contains("more characters)"), "{message}");
    }
}

/// Declared sizes far beyond the data: the model claims the most skin vertices allowed and the target four
/// billion, with the arrays of the small valid documents. Both are refused from the array lengths without
/// allocating for the declared count (1 MiB: far below the 8 MiB a million-vertex u0 alone would take).
#[test]
fn declared_vertex_counts_allocate_nothing_for_themselves() {
    let mut model = synthetic::model(12, 3, 4, 7);
    model.skin.n_vertices = gazeskin_shared::model::MAX_VERTICES;
    let message = check_parser("decode_model", &encode_model(&model).unwrap(), 1 << 20, decode_model);
    assert!(message.expect("refused").contains("skin.rest_u"));
    let mut target = synthetic::target(3, 2).0;
    target.mesh.n_vertices = u32::MAX;
    let message = check_parser("decode_target", &encode_target(&target).unwrap(), 1 << 20, decode_target);
    assert!(message.expect("refused").contains("mesh.positions_mm"));
}
