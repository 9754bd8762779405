//! `sim --export-scene`: the simulated sensor data as files (`scene.json` and
//! `points.bin`) for an outside tool (`tests/ros/write_bag.py`, rosbags) to turn into a
//! ROS 2 bag, so that bag replay is checked against data written by someone else.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::Serialize;
use sitetrack_perception::CameraConfig;

use crate::sim::SimFrame;

fn context<'a>(what: &'static str, path: &'a Path) -> impl FnOnce(io::Error) -> io::Error + 'a {
    move |e| io::Error::new(e.kind(), format!("{what} {}: {e}", path.display()))
}

/// `scene.json` of an export: what the bag's messages are made from.
#[derive(Debug, Serialize)]
struct SceneFile {
    /// The panorama the boxes are on.
    panorama_width_px: f64,
    /// Little-endian f32 x, y, z of every frame's points, in order, in `points.bin`.
    points_file: &'static str,
    frames: Vec<SceneFrame>,
}

#[derive(Debug, Serialize)]
struct SceneFrame {
    stamp_ns: i64,
    /// The SLAM pose of the LiDAR in the map frame.
    position: [f64; 3],
    orientation_xyzw: [f64; 4],
    points: usize,
    boxes: Vec<SceneBox>,
}

#[derive(Debug, Serialize)]
struct SceneBox {
    u_min: f64,
    u_max: f64,
    /// Top and bottom rows, when the box has them.
    rows: Option<[f64; 2]>,
    label: &'static str,
    score: f32,
}

/// The simulated sensor data, written for an outside tool to turn into a bag.
#[derive(Debug)]
pub struct SceneExport {
    dir: PathBuf,
    points: BufWriter<File>,
    scene: SceneFile,
}

impl SceneExport {
    /// Creates `dir` and its `points.bin`; `frames` is a capacity hint.
    pub fn create(dir: &Path, camera: &CameraConfig, frames: u32) -> io::Result<Self> {
        std::fs::create_dir_all(dir).map_err(context("cannot create", dir))?;
        let path = dir.join("points.bin");
        let points = BufWriter::new(File::create(&path).map_err(context("cannot create", &path))?);
        let scene = SceneFile {
            panorama_width_px: camera.panorama_width_px,
            points_file: "points.bin",
            frames: Vec::with_capacity(frames as usize),
        };
        Ok(Self { dir: dir.to_path_buf(), points, scene })
    }

    /// Appends one simulated frame.
    pub fn frame(&mut self, f: &SimFrame) -> io::Result<()> {
        for p in &f.points_in_map {
            for v in p {
                self.points.write_all(&v.to_le_bytes())?;
            }
        }
        let t = f.map_from_lidar.translation.vector;
        let q = f.map_from_lidar.rotation.coords;
        self.scene.frames.push(SceneFrame {
            stamp_ns: f.stamp_ns,
            position: [t.x, t.y, t.z],
            orientation_xyzw: [q.x, q.y, q.z, q.w],
            points: f.points_in_map.len(),
            boxes: f
                .boxes
                .iter()
                .map(|b| SceneBox { u_min: b.u_min, u_max: b.u_max, rows: b.rows, label: b.label.as_str(), score: b.score })
                .collect(),
        });
        Ok(())
    }

    /// Flushes `points.bin` and writes `scene.json`.
    pub fn finish(mut self) -> io::Result<()> {
        self.points.flush()?;
        let path = self.dir.join("scene.json");
        std::fs::write(&path, serde_json::to_vec(&self.scene)?).map_err(context("cannot write", &path))?;
        Ok(())
    }
}
