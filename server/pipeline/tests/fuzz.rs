//! Fuzz tests of the pipeline's parsers of uploads: capture sets (MessagePack and JSON, decoded and
//! validated), meshes (OBJ and GLB) and the landmarks JSON. Each gets random bytes and mutations of a valid
//! document (`shared/tests/fuzz_support`), for a fixed number of cases from a fixed seed, and must return `Ok`
//! or an error with a bounded message, without panicking and without a giant allocation; the declared-size
//! attacks are replayed by name. The long runs are the cargo-fuzz targets in `fuzz/`.

#[path = "../../../shared/tests/fuzz_support/mod.rs"]
mod fuzz_support;

use fuzz_support::{check_parser, config, default_alloc_limit, hostile, write_seed};
use gazeskin_pipeline::capture::actor::{ActorConfig, VirtualActor};
use gazeskin_pipeline::capture::{CaptureSet, decode_capture, encode_capture, encode_capture_json};
use gazeskin_pipeline::mesh::{ImportLimits, MeshFormat, import_mesh};
use gazeskin_pipeline::transfer::Landmarks;
use proptest::prelude::*;

/// Cases per parser and CI run (the whole file takes about 6 s in release on the project's 2-core machine).
const CASES: u32 = 15_000;

/// A valid capture set of the virtual actor, cut to two frames (decoding and validation need no more).
fn capture() -> CaptureSet {
    let config =
        ActorConfig { seed: 3, n_random_gaze_frames: 1, n_blinks: 1, skin_spacing_mm: 12.0, ..ActorConfig::default() };
    let mut set = VirtualActor::new(config).expect("the actor config is valid").capture();
    set.frames.truncate(2);
    set
}

/// A small OBJ with what uploads carry: groups, materials, UVs, normals, a quad and negative indices.
const OBJ: &str = "# head\nmtllib head.mtl\no head\ng skin\nusemtl skin\n\
    v 0 0 0\nv 10 0 0\nv 10 10 0\nv 0 10 0\nv 5 5 3\n\
    vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\n\
    f 1/1/1 2/2/1 3/3/1 4/4/1\nf -5/1 -4/2 -1/3\ng eye\nf 2//1 3//1 5//1\n";

/// A GLB: `json` and `bin` chunks, both padded to 4 bytes as the glTF spec requires.
fn glb(json: &str, bin: &[u8]) -> Vec<u8> {
    let pad = |mut v: Vec<u8>, with: u8| {
        v.resize(v.len().next_multiple_of(4), with);
        v
    };
    let (json, bin) = (pad(json.as_bytes().to_vec(), b' '), pad(bin.to_vec(), 0));
    let total = 12 + 8 + json.len() + 8 + bin.len();
    let mut out = Vec::with_capacity(total);
    for (chunk, tag) in [(&json, b"JSON"), (&bin, b"BIN\0")] {
        if out.is_empty() {
            out.extend(b"glTF");
            out.extend(2u32.to_le_bytes());
            out.extend((total as u32).to_le_bytes());
        }
        out.extend((chunk.len() as u32).to_le_bytes());
        out.extend(tag);
        out.extend(chunk.iter());
    }
    out
}

/// The binary chunk of [`TRIANGLE_JSON`]: three positions in metres, three UVs, three u16 indices.
fn triangle_bin() -> Vec<u8> {
    let mut bin = Vec::new();
    for c in [0.0f32, 0.0, 0.0, 0.2, 0.0, 0.0, 0.0, 0.15, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0] {
        bin.extend(c.to_le_bytes());
    }
    for i in [0u16, 1, 2] {
        bin.extend(i.to_le_bytes());
    }
    bin
}

/// One triangle with UVs and indices and a named node with a translation.
const TRIANGLE_JSON: &str = r#"{"asset":{"version":"2.0"},
    "buffers":[{"byteLength":66}],
    "bufferViews":[{"buffer":0,"byteOffset":0,"byteLength":36},{"buffer":0,"byteOffset":36,"byteLength":24},
                   {"buffer":0,"byteOffset":60,"byteLength":6}],
    "accessors":[
      {"bufferView":0,"componentType":5126,"count":3,"type":"VEC3","min":[0,0,0],"max":[0.2,0.15,0]},
      {"bufferView":1,"componentType":5126,"count":3,"type":"VEC2"},
      {"bufferView":2,"componentType":5123,"count":3,"type":"SCALAR"}],
    "meshes":[{"name":"head","primitives":[{"attributes":{"POSITION":0,"TEXCOORD_0":1},"indices":2}]}],
    "nodes":[{"mesh":0,"name":"head","translation":[0,0.01,0]}],
    "scenes":[{"nodes":[0]}],"scene":0}"#;

fn triangle_glb() -> Vec<u8> {
    glb(TRIANGLE_JSON, &triangle_bin())
}

/// Landmarks with both spellings of a landmark (vertex and point) and every lid margin.
const LANDMARKS: &str = r#"{"eye_corners": {"left_outer": 3, "left_inner": [1.5, 2.0, -3.25], "right_inner": 5,
    "right_outer": 7}, "lid_margins": {"left_upper": [10, 11, 12], "left_lower": [13], "right_upper": [14, 15],
    "right_lower": [16]}}"#;

/// Vertices of the mesh the landmarks are checked against.
const LANDMARK_MESH_VERTICES: usize = 100;

fn check_capture(bytes: &[u8]) -> Option<String> {
    check_parser("decode_capture", bytes, default_alloc_limit(bytes), decode_capture)
}

fn check_mesh(bytes: &[u8], hint: Option<MeshFormat>) -> Option<String> {
    check_parser("import_mesh", bytes, default_alloc_limit(bytes), |b| import_mesh(b, hint, &ImportLimits::default()))
}

fn check_landmarks(bytes: &[u8]) -> Option<String> {
    check_parser("Landmarks::parse", bytes, default_alloc_limit(bytes), |b| Landmarks::parse(b, LANDMARK_MESH_VERTICES))
}

#[test]
fn seeds_are_valid_documents() {
    // The mutations start from documents that parse, so they probe the checks behind the syntax.
    let (gzc, json) = (encode_capture(&capture()).unwrap(), encode_capture_json(&capture()).unwrap());
    for (target, name, bytes) in [
        ("capture", "capture.gzc", &gzc),
        ("capture", "capture.json", &json),
        ("mesh", "head.obj", &OBJ.as_bytes().to_vec()),
        ("mesh", "triangle.glb", &triangle_glb()),
        ("landmarks", "landmarks.json", &LANDMARKS.as_bytes().to_vec()),
    ] {
        write_seed(target, name, bytes);
    }
    decode_capture(&gzc).unwrap();
    decode_capture(&json).unwrap();
    import_mesh(OBJ.as_bytes(), None, &ImportLimits::default()).unwrap();
    import_mesh(&triangle_glb(), None, &ImportLimits::default()).unwrap();
    Landmarks::parse(LANDMARKS.as_bytes(), LANDMARK_MESH_VERTICES).unwrap();
}

proptest! {
    #![proptest_config(config(CASES))]

    #[test]
    fn capture_messagepack(bytes in hostile(encode_capture(&capture()).unwrap())) {
        check_capture(&bytes);
    }

    #[test]
    fn capture_json(bytes in hostile(encode_capture_json(&capture()).unwrap())) {
        check_capture(&bytes);
    }

    #[test]
    fn obj(bytes in hostile(OBJ.as_bytes().to_vec())) {
        check_mesh(&bytes, None);
        check_mesh(&bytes, Some(MeshFormat::Obj));
    }

    #[test]
    fn glb_files(bytes in hostile(triangle_glb())) {
        check_mesh(&bytes, None);
        check_mesh(&bytes, Some(MeshFormat::Glb));
    }

    #[test]
    fn landmarks_json(bytes in hostile(LANDMARKS.as_bytes().to_vec())) {
        check_landmarks(&bytes);
    }
}

/// A capture whose magic is 1e5 characters long: the message quoted it whole. Regression test: it quotes 300,
/// in both encodings.
#[test]
fn a_long_capture_magic_is_quoted_in_part() {
    let mut set = capture();
    set.magic = "x".repeat(100_000);
    for bytes in [encode_capture(&set).unwrap(), encode_capture_json(&set).unwrap()] {
        let message = check_capture(&bytes).expect("a wrong magic is refused");
        assert!(message.contains("(99700 more characters)"), "{message:.400}");
    }
}

/// Landmarks with a 1e5-character unknown field: serde_json's message quoted the name whole. Regression test.
#[test]
fn a_long_unknown_landmarks_field_is_quoted_in_part() {
    let json = format!(r#"{{"{}": 1, "eye_corners": {{}}}}"#, "z".repeat(100_000));
    let message = check_landmarks(json.as_bytes()).expect("an unknown field is refused");
    assert!(message.contains("more characters)") && message.contains("send landmarks"), "{message:.400}");
}

/// An OBJ face whose vertex index is 1e5 characters of junk: the message quoted it whole. Regression test.
#[test]
fn a_long_obj_face_index_is_quoted_in_part() {
    let obj = format!("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3{}\n", "q".repeat(100_000));
    let message = check_mesh(obj.as_bytes(), None).expect("a junk index is refused");
    assert!(message.contains("more characters)"), "{message:.400}");
}

/// A capture declaring the most skin vertices allowed (2^20) and the most control points (64) with the skin
/// arrays of a small one: validation built its zero-filled model shell for the declared counts first.
#[test]
fn a_declared_vertex_count_allocates_nothing_for_itself() {
    let mut set = capture();
    set.skin.n_vertices = gazeskin_shared::model::MAX_VERTICES;
    set.n_control_points = 64;
    for bytes in [encode_capture(&set).unwrap(), encode_capture_json(&set).unwrap()] {
        // 1 MiB over the input: an 8 MiB u0 for the declared count would be far above it.
        let message = check_parser("decode_capture", &bytes, bytes.len() + (1 << 20), decode_capture);
        assert!(message.expect("refused").contains("skin.rest_u"));
    }
}

/// A GLB whose POSITION accessor declares u32::MAX elements over a 36-byte view: refused before reading.
#[test]
fn a_glb_declaring_four_billion_positions_allocates_nothing_for_them() {
    let json = TRIANGLE_JSON.replacen(r#""count":3,"type":"VEC3""#, r#""count":4294967295,"type":"VEC3""#, 1);
    let bytes = glb(&json, &triangle_bin());
    let message = check_parser("import_mesh", &bytes, 1 << 20, |b| import_mesh(b, None, &ImportLimits::default()));
    let message = message.expect("a declared count past the buffer is refused");
    assert!(message.contains("4294967295") || message.contains("accessor"), "{message}");
}
