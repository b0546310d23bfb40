//! The default head over HTTP: the server binds it to the default subject on first start, serves it with its
//! albedo, and does not rebuild it on the next start; the ICT-FaceKit face likewise.

use std::time::Duration;

use reqwest::StatusCode;
use reqwest::header;

use gazeskin_pipeline::character::HeadConfig;
use gazeskin_pipeline::character::ict::FaceConfig;

use crate::support::{TestServer, client, job_for, wait_default, wait_job};

/// A coarse head with a small albedo: the binding and serving do not need the full resolution.
fn small_config() -> HeadConfig {
    HeadConfig { fine_spacing_mm: 2.0, medium_spacing_mm: 3.0, coarse_spacing_mm: 5.0, albedo_width: 256, seed: 1 }
}

#[tokio::test]
async fn the_server_binds_the_default_head_on_first_start_and_keeps_it() {
    let server = TestServer::start("head", |c| {
        c.default_head = true;
        c.head = small_config();
    })
    .await;
    wait_default(&server).await;
    let c = client();
    // The head's transfer job starts once the subject exists.
    let job = job_for(&server, "head").await;
    let done = wait_job(&server, &job, Duration::from_secs(300)).await;
    assert_eq!(done["state"], "succeeded", "{done}");
    assert_eq!(done["kind"], "transfer_target");

    let meta: serde_json::Value =
        c.get(server.url("/api/subjects/default/targets/head")).send().await.unwrap().json().await.unwrap();
    assert_eq!(meta["name"], "default head");
    assert_eq!(meta["subject_id"], "default");
    let textures = meta["textures"].as_array().unwrap();
    let albedo = textures.iter().find(|t| t["kind"]["kind"] == "albedo").expect("albedo texture info");
    assert_eq!(
        (albedo["domain_min"].clone(), albedo["domain_max"].clone()),
        (serde_json::json!([0.0, 0.0]), serde_json::json!([1.0, 1.0]))
    );
    let files: Vec<&str> = meta["artifacts"].as_array().unwrap().iter().map(|a| a["name"].as_str().unwrap()).collect();
    assert!(files.contains(&"albedo.jpg") && files.contains(&"skull_depth.png"), "{files:?}");

    let model = c.get(server.url("/api/subjects/default/targets/head/model")).send().await.unwrap();
    assert_eq!(model.status(), StatusCode::OK);
    assert_eq!(model.headers()[header::CONTENT_TYPE], "application/vnd.gazeskin.target+msgpack");
    let target = gazeskin_shared::target::decode_target(&model.bytes().await.unwrap()).unwrap();
    assert_eq!(target.mesh.uvs.len(), 2 * target.n_vertices());

    let jpeg = c.get(server.url("/api/subjects/default/targets/head/files/albedo.jpg")).send().await.unwrap();
    assert_eq!(jpeg.status(), StatusCode::OK);
    assert_eq!(jpeg.headers()[header::CONTENT_TYPE], "image/jpeg");
    assert_eq!(jpeg.headers()[header::CACHE_CONTROL], "no-cache");
    let etag = jpeg.headers()[header::ETAG].clone();
    let img = image::load_from_memory_with_format(&jpeg.bytes().await.unwrap(), image::ImageFormat::Jpeg).unwrap();
    assert_eq!(img.width() as u64, albedo["width"].as_u64().unwrap());
    assert_eq!(img.color(), image::ColorType::Rgb8);
    let again = c
        .get(server.url("/api/subjects/default/targets/head/files/albedo.jpg"))
        .header(header::IF_NONE_MATCH, etag)
        .send()
        .await
        .unwrap();
    assert_eq!(again.status(), StatusCode::NOT_MODIFIED);
    let jobs_before: serde_json::Value = c.get(server.url("/api/jobs")).send().await.unwrap().json().await.unwrap();

    // A second start over the same data finds subject and head and starts no job.
    let (data, _) = server.stop().await;
    let mut config = crate::support::test_config(&data.0);
    config.default_head = true;
    config.head = small_config();
    let server = TestServer::start_in(data, config).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let jobs_after: serde_json::Value = c.get(server.url("/api/jobs")).send().await.unwrap().json().await.unwrap();
    assert_eq!(jobs_after["jobs"].as_array().unwrap().len(), jobs_before["jobs"].as_array().unwrap().len());
    let still: serde_json::Value =
        c.get(server.url("/api/subjects/default/targets/head")).send().await.unwrap().json().await.unwrap();
    assert_eq!(still["created_unix_ms"], meta["created_unix_ms"]);
    server.stop().await;
}

#[tokio::test]
async fn the_server_binds_the_ict_face_on_first_start_with_its_own_eyeballs_and_an_albedo() {
    let server = TestServer::start("face", |c| {
        c.default_face = true;
        c.face = FaceConfig { albedo_size: 256, seed: 1 };
    })
    .await;
    wait_default(&server).await;
    let c = client();
    let job = job_for(&server, "face").await;
    let done = wait_job(&server, &job, Duration::from_secs(300)).await;
    assert_eq!(done["state"], "succeeded", "{done}");

    let meta: serde_json::Value =
        c.get(server.url("/api/subjects/default/targets/face")).send().await.unwrap().json().await.unwrap();
    assert_eq!(meta["name"], "ICT-FaceKit face");
    assert_eq!(meta["n_vertices"], 26719);
    // Its own eyeballs, aligned by its eye-corner landmarks, its lash strips found.
    assert_eq!(meta["report"]["globes"], "mesh eyeballs", "{meta}");
    assert_eq!(meta["report"]["alignment"], "landmarks", "{meta}");
    assert!(meta["report"]["n_lash_vertices"].as_u64().unwrap() > 1000, "{meta}");
    for (name, side) in [("albedo.jpg", 256), ("skin_detail.jpg", 128)] {
        let jpeg = c.get(server.url(&format!("/api/subjects/default/targets/face/files/{name}"))).send().await.unwrap();
        assert_eq!(jpeg.status(), StatusCode::OK, "{name}");
        assert_eq!(jpeg.headers()[header::CONTENT_TYPE], "image/jpeg", "{name}");
        let img = image::load_from_memory_with_format(&jpeg.bytes().await.unwrap(), image::ImageFormat::Jpeg).unwrap();
        assert_eq!((img.width(), img.height(), img.color()), (side, side, image::ColorType::Rgb8), "{name}");
    }
    let model = c.get(server.url("/api/subjects/default/targets/face/model")).send().await.unwrap();
    let target = gazeskin_shared::target::decode_target(&model.bytes().await.unwrap()).unwrap();
    assert_eq!(target.mesh.uvs.len(), 2 * target.n_vertices());
    server.stop().await;
}
