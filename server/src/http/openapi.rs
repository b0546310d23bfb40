//! The route table and the OpenAPI 3 description generated from it: `app` registers exactly these routes.

use serde_json::{Value, json};

/// Which handler a route has.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RouteId {
    /// `GET /api/health`.
    Health,
    /// `GET /api/openapi.json`.
    OpenApi,
    /// `GET /api/subjects`.
    ListSubjects,
    /// `POST /api/subjects`.
    CreateSubject,
    /// `GET /api/subjects/{id}`.
    GetSubject,
    /// `GET /api/subjects/{id}/model`.
    GetModel,
    /// `GET /api/subjects/{id}/textures/{name}`.
    GetTexture,
    /// `GET /api/subjects/{id}/files/{name}`.
    GetFile,
    /// `GET /api/artifacts/{hash}/{name}`.
    GetArtifact,
    /// `GET /api/jobs`.
    ListJobs,
    /// `GET /api/jobs/{id}`.
    GetJob,
    /// `DELETE /api/jobs/{id}`.
    CancelJob,
    /// `GET /api/jobs/{id}/events`.
    JobEvents,
    /// `POST /api/subjects/{id}/targets`.
    CreateTarget,
    /// `GET /api/subjects/{id}/targets`.
    ListTargets,
    /// `GET /api/subjects/{id}/targets/{target}`.
    GetTarget,
    /// `GET /api/subjects/{id}/targets/{target}/model`.
    GetTargetModel,
    /// `GET /api/subjects/{id}/targets/{target}/files/{name}`.
    GetTargetFile,
}

/// One route: method, path (axum syntax, which is also OpenAPI's), and its description.
#[derive(Clone, Copy, Debug)]
pub struct Route {
    /// Handler.
    pub id: RouteId,
    /// HTTP method, lower case.
    pub method: &'static str,
    /// Path with `{param}` segments.
    pub path: &'static str,
    /// One-line summary.
    pub summary: &'static str,
    /// Status codes it answers with besides errors of the common kinds, and what they mean.
    pub responses: &'static [(u16, &'static str, &'static str)],
}

const JSON: &str = "application/json";
const MODEL: &str = "application/vnd.gazeskin.model+msgpack";
const PNG: &str = "image/png";
const SSE: &str = "text/event-stream";
const ANY: &str = "application/octet-stream";

/// Every route of the server.
pub const ROUTES: &[Route] = &[
    Route {
        id: RouteId::Health,
        method: "get",
        path: "/api/health",
        summary: "liveness",
        responses: &[(200, "ok", JSON)],
    },
    Route {
        id: RouteId::OpenApi,
        method: "get",
        path: "/api/openapi.json",
        summary: "this description",
        responses: &[(200, "OpenAPI 3 document", JSON)],
    },
    Route {
        id: RouteId::ListSubjects,
        method: "get",
        path: "/api/subjects",
        summary: "list subjects",
        responses: &[(200, "subjects with ids, names and sizes", JSON)],
    },
    Route {
        id: RouteId::CreateSubject,
        method: "post",
        path: "/api/subjects",
        summary: "upload a capture set (MessagePack or JSON) and build a subject from it as a job; query: id, name",
        responses: &[
            (202, "job started; Location is the job", JSON),
            (409, "the id exists or is being built", JSON),
            (413, "body larger than the capture limit", JSON),
            (415, "not application/msgpack or application/json", JSON),
            (422, "the capture set is malformed or unusable", JSON),
            (503, "every job slot is taken; Retry-After says when to retry", JSON),
        ],
    },
    Route {
        id: RouteId::GetSubject,
        method: "get",
        path: "/api/subjects/{id}",
        summary: "subject metadata: fit report, components, explained variance, textures, artifact URLs and hashes",
        responses: &[(200, "metadata", JSON)],
    },
    Route {
        id: RouteId::GetModel,
        method: "get",
        path: "/api/subjects/{id}/model",
        summary: "the reduced model (U, W, u0, skin mesh, apertures) the client downloads; ETag, 304, gzip/br, ranges",
        responses: &[(200, "model document", MODEL), (206, "a byte range", MODEL), (304, "not modified", MODEL)],
    },
    Route {
        id: RouteId::GetTexture,
        method: "get",
        path: "/api/subjects/{id}/textures/{name}",
        summary: "a baked 16-bit PNG texture (skull_depth.png, skull_normal.png, globe_depth_left.png, ...)",
        responses: &[(200, "PNG", PNG), (206, "a byte range", PNG), (304, "not modified", PNG)],
    },
    Route {
        id: RouteId::GetFile,
        method: "get",
        path: "/api/subjects/{id}/files/{name}",
        summary: "any artifact of a subject by name (model.gzm, model-full.gzm, textures)",
        responses: &[(200, "the file", ANY), (206, "a byte range", ANY), (304, "not modified", ANY)],
    },
    Route {
        id: RouteId::GetArtifact,
        method: "get",
        path: "/api/artifacts/{hash}/{name}",
        summary: "an immutable artifact by content hash (cache forever)",
        responses: &[(200, "the file", ANY), (206, "a byte range", ANY), (304, "not modified", ANY)],
    },
    Route {
        id: RouteId::ListJobs,
        method: "get",
        path: "/api/jobs",
        summary: "list jobs, newest first",
        responses: &[(200, "jobs", JSON)],
    },
    Route {
        id: RouteId::GetJob,
        method: "get",
        path: "/api/jobs/{id}",
        summary: "a job's state, stage and fraction",
        responses: &[(200, "job", JSON)],
    },
    Route {
        id: RouteId::CancelJob,
        method: "delete",
        path: "/api/jobs/{id}",
        summary: "cancel a running job (nothing of it is stored)",
        responses: &[(202, "cancel requested", JSON), (409, "the job has already ended", JSON)],
    },
    Route {
        id: RouteId::JobEvents,
        method: "get",
        path: "/api/jobs/{id}/events",
        summary: "server-sent events of a job's progress: `progress` events, then one `end` event",
        responses: &[(200, "event stream", SSE)],
    },
    Route {
        id: RouteId::CreateTarget,
        method: "post",
        path: "/api/subjects/{id}/targets",
        summary: "upload a character mesh (multipart: mesh = OBJ or binary glTF, optional landmarks JSON, name, id) and transfer the subject's model onto it as a job",
        responses: &[
            (202, "job started; Location is the job", JSON),
            (409, "the target id exists or is being transferred", JSON),
            (413, "body larger than the upload limit", JSON),
            (415, "not multipart/form-data", JSON),
            (422, "the mesh or landmarks are unusable, or the eye region cannot be found (send landmarks)", JSON),
            (503, "every job slot is taken; Retry-After says when to retry", JSON),
        ],
    },
    Route {
        id: RouteId::ListTargets,
        method: "get",
        path: "/api/subjects/{id}/targets",
        summary: "list the characters bound to a subject",
        responses: &[(200, "targets", JSON)],
    },
    Route {
        id: RouteId::GetTarget,
        method: "get",
        path: "/api/subjects/{id}/targets/{target}",
        summary: "target metadata: transfer report (registration and eye-corner errors), textures, artifact URLs",
        responses: &[(200, "metadata", JSON)],
    },
    Route {
        id: RouteId::GetTargetModel,
        method: "get",
        path: "/api/subjects/{id}/targets/{target}/model",
        summary: "the full target document (version 1): rest mesh, B, extrapolation, its reduced model, globes",
        responses: &[(200, "target document", "application/vnd.gazeskin.target+msgpack"), (304, "not modified", JSON)],
    },
    Route {
        id: RouteId::GetTargetFile,
        method: "get",
        path: "/api/subjects/{id}/targets/{target}/files/{name}",
        summary: "a file of a target: target.gzt, client.gzt (the client form) or its own maps (skull_depth.png, ...)",
        responses: &[(200, "the file", ANY), (206, "a byte range", ANY), (304, "not modified", ANY)],
    },
];

/// The OpenAPI 3.0 document of [`ROUTES`].
pub fn document() -> Value {
    let mut paths = serde_json::Map::new();
    for r in ROUTES {
        let params: Vec<Value> = r
            .path
            .split('/')
            .filter_map(|seg| seg.strip_prefix('{').and_then(|s| s.strip_suffix('}')))
            .map(|name| json!({ "name": name, "in": "path", "required": true, "schema": { "type": "string" } }))
            .collect();
        let mut responses = serde_json::Map::new();
        for (code, what, media) in r.responses {
            responses.insert(code.to_string(), json!({ "description": what, "content": { *media: {} } }));
        }
        for (code, what) in [(400, "bad request (bad id, query or hash)"), (404, "not found"), (500, "internal error")]
        {
            responses.entry(code.to_string()).or_insert(json!({
                "description": what,
                "content": { JSON: { "schema": { "$ref": "#/components/schemas/Error" } } }
            }));
        }
        let mut op = json!({ "summary": r.summary, "operationId": format!("{:?}", r.id), "parameters": params, "responses": responses });
        if r.id == RouteId::CreateTarget {
            op["requestBody"] = json!({
                "required": true,
                "content": { "multipart/form-data": { "schema": { "type": "object", "required": ["mesh"], "properties": {
                    "mesh": { "type": "string", "format": "binary", "description": "OBJ or binary glTF (.glb, embedded buffers)" },
                    "landmarks": { "type": "string", "format": "binary", "description": "JSON {\"eye_corners\": {\"left_outer\": vertex or [x,y,z], \"left_inner\", \"right_inner\", \"right_outer\"}}" },
                    "name": { "type": "string" },
                    "id": { "type": "string", "pattern": "^[a-z0-9][a-z0-9-]{0,63}$" }
                } } } }
            });
        }
        if r.id == RouteId::CreateSubject {
            op["parameters"] = json!([
                { "name": "id", "in": "query", "required": false, "schema": { "type": "string", "pattern": "^[a-z0-9][a-z0-9-]{0,63}$" } },
                { "name": "name", "in": "query", "required": false, "schema": { "type": "string", "maxLength": 200 } }
            ]);
            op["requestBody"] = json!({
                "required": true,
                "description": "a capture set as `gazeskin capture` writes it (format: server/pipeline/src/capture/mod.rs)",
                "content": { "application/msgpack": {}, "application/json": {} }
            });
        }
        let entry = paths.entry(r.path.to_string()).or_insert_with(|| json!({}));
        entry[r.method] = op;
    }
    json!({
        "openapi": "3.0.3",
        "info": {
            "title": "gazeskin model server",
            "version": env!("CARGO_PKG_VERSION"),
            "description": "Stores subject models of gaze-driven eye-region animation, builds them from capture sets, and serves the reduced model and baked textures."
        },
        "paths": paths,
        "components": { "schemas": { "Error": {
            "type": "object",
            "required": ["error"],
            "properties": { "error": { "type": "object", "required": ["code", "message", "hint"], "properties": {
                "code": { "type": "string" }, "message": { "type": "string" }, "hint": { "type": "string" }
            } } }
        } } }
    })
}
