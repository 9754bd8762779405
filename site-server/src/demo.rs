//! `site-server demo`: the server and `N` simulated robots in one process, on embedded
//! defaults (Zenoh on loopback, SQLite in a local directory).
//!
//! All robots simulate the same bricklaying scene with the same workers (one `seed`,
//! one start stamp), each on its own walk up and down the long corridor (robot 1 on the
//! paper's), so their views overlap. (A walk in the short corridor sees the long
//! corridor's walls at grazing angles past the corner and the grid makes ghosts of them;
//! `robot-agent eval` with `robot_path = "short-corridor"` shows it.) Each robot's SLAM map
//! frame sits elsewhere in the site frame (as a SLAM map starts where its robot
//! started), and the server is told where: the tracks it serves are in the site frame.
//!
//! The demo runs production's security: mutual TLS and the per-robot access control,
//! with a site PKI it makes in `{data_dir}/pki` on first start ([`provision`]): a CA, the
//! server's certificate for `localhost` and `127.0.0.1`, one certificate per robot and
//! one for the viewer [`VIEWER`].

use std::path::PathBuf;

use std::sync::Arc;

use axum::Json;
use axum::extract::{Path, State};
use axum::http::Method;
use axum::routing::post;
use robot_agent::{AgentConfig, AgentError, AgentIdentity, RunSummary, SourceConfig, ZenohConfig};
use sitetrack_common::{Clock, WallClock};
use sitetrack_perception::{PipelineConfig, PlanarPose};
use sitetrack_sim::{RobotPath, SceneSpec, SimConfig};
use tokio::sync::{Mutex, oneshot};
use utoipa::OpenApi;

use sitetrack_proto::Id;

use crate::api::{Access, Problem, ProblemBody, Routes};
use crate::auth::Scope;
use crate::certs::{Holder, Pki};
use crate::config::{RobotConfig, ServerConfig, ServerZenohConfig};
use crate::server::Server;

/// The viewer certificate the demo makes (`{data_dir}/pki/viewers/viewer.pem`).
pub const VIEWER: &str = "viewer";

/// Days the demo's certificates are valid.
const DEMO_CERT_DAYS: u32 = 365;

/// Side of the square the scene (and every robot's grid) covers, m.
const SCENE_SIDE_M: f64 = 10.5;

/// How to run the demo.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoOptions {
    /// Simulated robots (1..=32).
    pub robots: usize,
    /// HTTP listen address.
    pub http_listen: String,
    /// Zenoh endpoint the server listens on and the robots connect to (`tls/...`).
    pub zenoh_endpoint: String,
    /// Data directory: the PKI, the admin token, and SQLite's file.
    pub data_dir: PathBuf,
    /// The store (`[store]`): SQLite in `data_dir` by default.
    pub store: crate::config::StoreConfig,
    /// The site id.
    pub site_id: String,
    /// Scene seed shared by all robots.
    pub seed: u64,
    /// Simulated seconds each robot runs for.
    pub duration_secs: f64,
    /// What the robots see (`--scene`: a named scene of `sim/scenes/` or a scene file;
    /// its structure must be the corridor's, which the robots' walks and grids assume).
    pub scene: SceneSpec,
    /// The robots render their fisheye cameras, take their boxes from it and send
    /// panorama thumbnails for the dashboard's robot panel (`--rendered-camera`).
    pub rendered_camera: bool,
}

impl Default for DemoOptions {
    fn default() -> Self {
        Self {
            robots: 2,
            http_listen: "127.0.0.1:8080".into(),
            zenoh_endpoint: "tls/127.0.0.1:7447".into(),
            data_dir: PathBuf::from("sitetrack-data/demo"),
            store: crate::config::StoreConfig::default(),
            site_id: "demo".into(),
            seed: 7,
            duration_secs: 3600.0,
            scene: SceneSpec::default(),
            rendered_camera: false,
        }
    }
}

/// Where robot `k` (1-based) has its map frame in the site, and how it walks.
pub fn placement(k: usize) -> (PlanarPose, RobotPath, u64) {
    let poses = [
        PlanarPose { x_m: 1.0, y_m: 4.0, yaw_deg: 0.0 },
        PlanarPose { x_m: 7.0, y_m: 2.0, yaw_deg: 90.0 },
        PlanarPose { x_m: 9.5, y_m: 6.0, yaw_deg: 180.0 },
        PlanarPose { x_m: 7.5, y_m: 9.0, yaw_deg: -90.0 },
    ];
    let pose = poses[(k - 1) % poses.len()];
    // Robot 1 walks as in the paper; the others get walks of their own (robot 2 starts
    // from the corridor's other end: an odd seed).
    let robot_seed = if k == 1 { 0 } else { 1001 + k as u64 };
    (pose, RobotPath::LongCorridor, robot_seed)
}

/// Robot `k`'s id, `robot-k`.
pub fn robot_id(k: usize) -> String {
    format!("robot-{k}")
}

/// The demo's PKI directory, `{data_dir}/pki`.
pub fn pki(o: &DemoOptions) -> Pki {
    Pki::new(o.data_dir.join("pki"))
}

fn demo_id(name: &str) -> anyhow::Result<Id> {
    Id::parse(name).ok_or_else(|| anyhow::anyhow!("{name:?} is not an id"))
}

/// Makes what the demo's PKI lacks: the CA and server certificate on first start, a
/// certificate for each robot and the viewer; certificates within a day of expiry are
/// re-issued. Returns the PKI.
pub fn provision(o: &DemoOptions) -> anyhow::Result<Pki> {
    let pki = pki(o);
    if !pki.exists() {
        pki.init(&["localhost".into(), "127.0.0.1".into()], 10 * DEMO_CERT_DAYS, DEMO_CERT_DAYS)?;
    }
    let soon = WallClock.now_ns() / 1_000_000_000 + 86_400;
    let holders = (1..=o.robots).map(|k| (Holder::Robot, robot_id(k))).chain([(Holder::Viewer, VIEWER.to_string())]);
    for (holder, name) in holders {
        let id = demo_id(&name)?;
        let cert = pki.files(holder, &id).certificate;
        if !cert.exists() || crate::certs::not_after(&cert).map_or(true, |t| t < soon) {
            pki.issue(holder, &id, DEMO_CERT_DAYS)?;
        }
    }
    Ok(pki)
}

/// The server's configuration for the demo (mutual TLS with the files of [`provision`]).
pub fn server_config(o: &DemoOptions) -> ServerConfig {
    let mut c = ServerConfig {
        site_id: o.site_id.clone(),
        http_listen: o.http_listen.clone(),
        data_dir: o.data_dir.clone(),
        store: o.store.clone(),
        zenoh: ServerZenohConfig {
            listen: vec![o.zenoh_endpoint.clone()],
            tls: Some(pki(o).server_files()),
            viewers: vec![VIEWER.into()],
            ..ServerZenohConfig::default()
        },
        ..ServerConfig::default()
    };
    for k in 1..=o.robots {
        let (p, _, _) = placement(k);
        c.robots.insert(robot_id(k), RobotConfig { site_from_map: p });
    }
    c
}

/// Robot `k`'s agent configuration: its walk, its map frame, and its grid placed over
/// the scene in that map frame.
pub fn agent_config(o: &DemoOptions, k: usize) -> AgentConfig {
    agent_config_with(o, k, PipelineConfig::default())
}

/// [`agent_config`] with `pipeline` as the robot's pipeline, its grid placed over the
/// scene at its own cell size.
pub fn agent_config_with(o: &DemoOptions, k: usize, mut pipeline: PipelineConfig) -> AgentConfig {
    let (scene_from_map, robot_path, robot_seed) = placement(k);
    let map_from_scene = scene_from_map.isometry3().inverse();
    let corners = [[0.0, 0.0], [SCENE_SIDE_M, 0.0], [0.0, SCENE_SIDE_M], [SCENE_SIDE_M, SCENE_SIDE_M]]
        .map(|[x, y]| map_from_scene * nalgebra::Point3::new(x, y, 0.0));
    let min_x = corners.iter().map(|p| p.x).fold(f64::INFINITY, f64::min);
    let max_x = corners.iter().map(|p| p.x).fold(f64::NEG_INFINITY, f64::max);
    let min_y = corners.iter().map(|p| p.y).fold(f64::INFINITY, f64::min);
    let max_y = corners.iter().map(|p| p.y).fold(f64::NEG_INFINITY, f64::max);
    let g = &mut pipeline.grid;
    g.origin_x_m = min_x;
    g.origin_y_m = min_y;
    g.cells_x = ((max_x - min_x) / g.resolution_m - 1e-6).ceil().max(1.0) as u32;
    g.cells_y = ((max_y - min_y) / g.resolution_m - 1e-6).ceil().max(1.0) as u32;
    AgentConfig {
        agent: AgentIdentity {
            site_id: o.site_id.clone(),
            robot_id: robot_id(k),
            map_frame_id: format!("map-{k}"),
            ..AgentIdentity::default()
        },
        source: SourceConfig::Sim {
            sim: Box::new(SimConfig {
                duration_secs: o.duration_secs,
                seed: o.seed,
                robot_path,
                robot_seed,
                scene_from_map,
                scene: o.scene.clone(),
                camera_render: sitetrack_sim::RenderConfig { enabled: o.rendered_camera, ..Default::default() },
                ..SimConfig::default()
            }),
            realtime: true,
        },
        zenoh: ZenohConfig {
            connect: vec![o.zenoh_endpoint.clone()],
            tls: demo_id(&robot_id(k)).ok().map(|id| pki(o).files(Holder::Robot, &id)),
            ..ZenohConfig::default()
        },
        ros: Default::default(),
        pipeline,
        detector: Default::default(),
        panorama_thumbnail: robot_agent::camera::ThumbnailConfig { enabled: o.rendered_camera, ..Default::default() },
    }
}

/// One simulated robot running in the background.
#[derive(Debug)]
pub struct RobotHandle {
    /// The robot's id.
    pub robot_id: String,
    stop: Option<oneshot::Sender<()>>,
    task: tokio::task::JoinHandle<Result<RunSummary, AgentError>>,
}

impl RobotHandle {
    /// Starts an agent whose first frame is stamped `start_ns`.
    pub fn spawn(config: AgentConfig, start_ns: i64) -> Self {
        let (tx, rx) = oneshot::channel::<()>();
        let robot_id = config.agent.robot_id.clone();
        let task = tokio::spawn(async move {
            robot_agent::run_from(&config, Some(start_ns), async {
                let _ = rx.await;
            })
            .await
        });
        Self { robot_id, stop: Some(tx), task }
    }

    /// Stops the agent (its liveliness token goes away) and waits for it.
    pub async fn stop(mut self) -> anyhow::Result<RunSummary> {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        Ok(self.task.await??)
    }
}

type Robots = Arc<Mutex<Vec<RobotHandle>>>;

/// The demo's controls, registered as the API's are.
pub(crate) fn routes() -> Routes<Robots> {
    Routes::default().route(Method::POST, "/api/v1/demo/robots/{id}/stop", Access::Needs(Scope::Admin), post(stop_robot_route))
}

#[derive(OpenApi)]
#[openapi(paths(stop_robot_route))]
struct DemoDoc;

/// The OpenAPI document of the demo's controls.
pub(crate) fn openapi() -> utoipa::openapi::OpenApi {
    DemoDoc::openapi()
}

/// The running demo.
#[derive(Debug)]
pub struct Demo {
    /// The site server.
    pub server: Server,
    robots: Robots,
    /// Stamp of every robot's first frame.
    pub start_ns: i64,
    /// An `admin` token for the API and dashboard (also in [`Demo::admin_token_path`]).
    pub admin_token: String,
    /// The file holding it (mode 0600).
    pub admin_token_path: PathBuf,
    /// The viewer's TLS files (a Zenoh session that may subscribe to the site's keys).
    pub viewer: sitetrack_common::TlsFiles,
}

/// The demo's admin token: the one in `{data_dir}/admin.token` if the store still holds it
/// unrevoked, else a new one written there.
fn admin_token(o: &DemoOptions) -> anyhow::Result<(String, PathBuf)> {
    let path = o.data_dir.join("admin.token");
    let store = o.store.open(&o.data_dir, &o.site_id)?;
    let store = store.as_ref();
    let known = store.tokens()?;
    if let Ok(text) = std::fs::read_to_string(&path) {
        let token = text.trim().to_string();
        let valid = known.iter().any(|t| !t.revoked && token.starts_with(&format!("st_{}_", t.id)));
        if valid {
            return Ok((token, path));
        }
    }
    let (token, _) = crate::auth::create_token(store, "demo-admin", std::slice::from_ref(&o.site_id), &[Scope::Admin], WallClock.now_ns())?;
    crate::certs::write_file(&path, &format!("{token}\n"), 0o600)?;
    Ok((token, path))
}

/// `POST /api/v1/demo/robots/{id}/stop`: stops a simulated robot, as if it were switched
/// off (its liveliness token goes away). Only the demo serves it.
#[utoipa::path(post, path = "/api/v1/demo/robots/{id}/stop", params(("id" = String, Path, description = "robot id")),
    responses((status = 200, description = "the robot stopped: `{stopped, frames_published}`"),
        (status = 404, body = ProblemBody, content_type = "application/problem+json")))]
async fn stop_robot_route(State(robots): State<Robots>, Path(id): Path<String>) -> Result<Json<serde_json::Value>, Problem> {
    let handle = {
        let mut list = robots.lock().await;
        let Some(i) = list.iter().position(|r| r.robot_id == id) else {
            return Err(Problem::not_found(format!("no running simulated robot {id:?}")));
        };
        list.remove(i)
    };
    let summary = handle.stop().await.map_err(Problem::internal)?;
    Ok(Json(serde_json::json!({ "stopped": id, "frames_published": summary.frames_published })))
}

impl Demo {
    /// Starts the server and the robots.
    pub async fn start(o: &DemoOptions) -> anyhow::Result<Self> {
        anyhow::ensure!((1..=32).contains(&o.robots), "--robots must be in 1..=32");
        anyhow::ensure!(o.zenoh_endpoint.starts_with("tls/"), "--zenoh must be a tls/ endpoint: the demo runs mutual TLS");
        let pki = provision(o)?;
        let (admin_token, admin_token_path) = admin_token(o)?;
        let robots: Robots = Arc::new(Mutex::new(Vec::new()));
        let server = Server::start_with_routes(server_config(o), routes().with_state(robots.clone())).await?;
        // The robots dial the port the server really bound (the option may say port 0).
        let bound = server.zenoh_endpoints().await;
        let o = DemoOptions { zenoh_endpoint: bound.first().cloned().unwrap_or_else(|| o.zenoh_endpoint.clone()), ..o.clone() };
        let start_ns = WallClock.now_ns();
        robots.lock().await.extend((1..=o.robots).map(|k| RobotHandle::spawn(agent_config(&o, k), start_ns)));
        let viewer = pki.files(Holder::Viewer, &demo_id(VIEWER)?);
        Ok(Self { server, robots, start_ns, admin_token, admin_token_path, viewer })
    }

    /// Stops one simulated robot; false if no such robot runs.
    pub async fn stop_robot(&self, robot_id: &str) -> anyhow::Result<bool> {
        let handle = {
            let mut list = self.robots.lock().await;
            let Some(i) = list.iter().position(|r| r.robot_id == robot_id) else { return Ok(false) };
            list.remove(i)
        };
        handle.stop().await?;
        Ok(true)
    }

    /// Stops the robots, then the server.
    pub async fn shutdown(self) -> anyhow::Result<()> {
        let robots: Vec<RobotHandle> = std::mem::take(&mut *self.robots.lock().await);
        for r in robots {
            r.stop().await?;
        }
        self.server.shutdown().await
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_robot_grid_covers_the_scene_in_its_map_frame() {
        let o = DemoOptions { robots: 4, scene: SceneSpec::named("machine").expect("a scene"), ..DemoOptions::default() };
        for k in 1..=4 {
            let a = agent_config(&o, k);
            a.pipeline.validate().unwrap();
            let g = &a.pipeline.grid;
            // The scene's 10.5 m square at the default cell size.
            let side = (10.5 / g.resolution_m).round() as u32;
            assert_eq!((g.cells_x, g.cells_y), (side, side), "robot {k}");
            let SourceConfig::Sim { sim, .. } = &a.source else { panic!("the demo simulates its robots") };
            sim.validate().unwrap();
            assert_eq!(sim.scene.name, "machine", "every robot sees the demo's scene");
            // The scene's centre lies inside the grid.
            let c = sim.scene_from_map.isometry3().inverse() * nalgebra::Point3::new(5.25, 5.25, 0.0);
            assert!(c.x > g.origin_x_m && c.x < g.origin_x_m + 10.5 && c.y > g.origin_y_m && c.y < g.origin_y_m + 10.5);
        }
        let s = server_config(&o);
        s.validate().unwrap();
        assert_eq!(s.robots.len(), 4);
    }
}
