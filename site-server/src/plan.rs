//! The site plan: a GeoJSON `FeatureCollection` in site coordinates (metres; x right, y
//! up, as the map), drawn under the map. Walls and edges are lines, areas polygons, any
//! `properties` kept as given (the dashboard reads `kind` and `name`). An `admin` sets it
//! (`PUT /api/v1/site/plan`), anyone who reads the site gets it.
//!
//! Only what is checked here is stored: the collection's shape, each geometry's type and
//! nesting, finite coordinates within `MAX_COORDINATE_M` of the origin (site coordinates,
//! not longitude and latitude scaled into the millions), at most `max_vertices` positions.

use serde_json::Value;

/// Coordinates farther than this from the site's origin are refused, metres.
pub const MAX_COORDINATE_M: f64 = 100_000.0;

/// A stored plan.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanRecord {
    /// The FeatureCollection, as JSON text.
    pub geojson: String,
    /// Who set it (the token's user).
    pub set_by: String,
    /// When, ns since the epoch.
    pub set_ns: i64,
}

/// What a valid plan holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlanSize {
    /// Features.
    pub features: usize,
    /// Positions over all geometries.
    pub vertices: usize,
}

/// Checks that `plan` is a FeatureCollection of site-frame geometries with at most
/// `max_vertices` positions; the error names the first offending member.
pub fn validate(plan: &Value, max_vertices: usize) -> Result<PlanSize, String> {
    if plan.get("type").and_then(Value::as_str) != Some("FeatureCollection") {
        return Err("type: must be \"FeatureCollection\"".into());
    }
    let features = plan.get("features").and_then(Value::as_array).ok_or("features: must be an array")?;
    let mut vertices = 0usize;
    for (i, f) in features.iter().enumerate() {
        let at = format!("features[{i}]");
        if f.get("type").and_then(Value::as_str) != Some("Feature") {
            return Err(format!("{at}.type: must be \"Feature\""));
        }
        match f.get("properties") {
            None | Some(Value::Null | Value::Object(_)) => {}
            Some(_) => return Err(format!("{at}.properties: must be an object or null")),
        }
        let g = f.get("geometry").ok_or_else(|| format!("{at}.geometry: missing"))?;
        let kind = g.get("type").and_then(Value::as_str).ok_or_else(|| format!("{at}.geometry.type: missing"))?;
        // The nesting of `coordinates` below the position level, and the least positions
        // of each innermost list.
        let (depth, least) = match kind {
            "Point" => (0, 0),
            "MultiPoint" => (1, 1),
            "LineString" => (1, 2),
            "MultiLineString" => (2, 2),
            "Polygon" => (2, 4),
            "MultiPolygon" => (3, 4),
            other => {
                return Err(format!(
                    "{at}.geometry.type: {other:?} is not one of Point, MultiPoint, LineString, MultiLineString, Polygon, MultiPolygon"
                ));
            }
        };
        let coordinates = g.get("coordinates").ok_or_else(|| format!("{at}.geometry.coordinates: missing"))?;
        positions(coordinates, depth, least, kind.ends_with("Polygon"), &format!("{at}.geometry.coordinates"), &mut vertices)?;
        if vertices > max_vertices {
            return Err(format!("{at}: the plan has more than {max_vertices} positions (http.plan_max_vertices)"));
        }
    }
    Ok(PlanSize { features: features.len(), vertices })
}

/// Walks `v`, `depth` list levels above its positions; lists right above the positions
/// hold at least `least` of them (and are closed rings when `rings`).
fn positions(v: &Value, depth: usize, least: usize, rings: bool, at: &str, count: &mut usize) -> Result<(), String> {
    if depth == 0 {
        return position(v, at).map(|_| *count += 1);
    }
    let items = v.as_array().ok_or_else(|| format!("{at}: must be an array"))?;
    if depth == 1 {
        if items.len() < least {
            return Err(format!("{at}: needs at least {least} positions, has {}", items.len()));
        }
        let mut ends = (None, None);
        for (i, p) in items.iter().enumerate() {
            let xy = position(p, &format!("{at}[{i}]"))?;
            ends = (ends.0.or(Some(xy)), Some(xy));
        }
        if rings && ends.0 != ends.1 {
            return Err(format!("{at}: a polygon's ring must end where it starts"));
        }
        *count += items.len();
        return Ok(());
    }
    for (i, item) in items.iter().enumerate() {
        positions(item, depth - 1, least, rings, &format!("{at}[{i}]"), count)?;
    }
    Ok(())
}

/// `[x, y]` or `[x, y, z]`, finite and within [`MAX_COORDINATE_M`].
fn position(v: &Value, at: &str) -> Result<(f64, f64), String> {
    let p = v.as_array().filter(|p| (2..=3).contains(&p.len())).ok_or_else(|| format!("{at}: a position is [x, y] in metres"))?;
    let mut xy = [0.0; 2];
    for (k, c) in p.iter().enumerate() {
        let c = c.as_f64().filter(|c| c.is_finite()).ok_or_else(|| format!("{at}[{k}]: must be a finite number"))?;
        if c.abs() > MAX_COORDINATE_M {
            return Err(format!("{at}[{k}]: {c} m is farther than {MAX_COORDINATE_M} m from the site's origin (site coordinates, metres)"));
        }
        if k < 2 {
            xy[k] = c;
        }
    }
    Ok((xy[0], xy[1]))
}

/// A plan image (a drawing or photo of the site) and where two reference points place
/// it; the file itself is stored beside it and read only when it is asked for.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanImageRecord {
    /// `image/png` or `image/jpeg`.
    pub media_type: String,
    /// The file's size, bytes.
    pub bytes: usize,
    /// Its size in pixels, from its header.
    pub width: u32,
    /// Its height in pixels.
    pub height: u32,
    /// Two reference points: `[u, v, x, y]`, pixel (u right, v down from the top-left
    /// corner) and where it lies in the site (metres).
    pub points: [[f64; 4]; 2],
    /// Who set it.
    pub set_by: String,
    /// When, ns since the epoch.
    pub set_ns: i64,
}

/// The image's size from its header: PNG (IHDR) or baseline/progressive JPEG (SOF).
pub fn image_size(media_type: &str, data: &[u8]) -> Result<(u32, u32), String> {
    let (w, h) = match media_type {
        "image/png" => {
            const SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];
            if data.len() < 24 || data[..8] != SIGNATURE || &data[12..16] != b"IHDR" {
                return Err("data: not a PNG file (signature and IHDR)".into());
            }
            let be = |i: usize| u32::from_be_bytes([data[i], data[i + 1], data[i + 2], data[i + 3]]);
            (be(16), be(20))
        }
        "image/jpeg" => jpeg_size(data).ok_or("data: not a JPEG file with a frame header")?,
        other => return Err(format!("media_type: {other:?} is not image/png or image/jpeg")),
    };
    if w == 0 || h == 0 || w > 20_000 || h > 20_000 {
        return Err(format!("data: {w} x {h} pixels is not a plan image (1..=20000 each way)"));
    }
    Ok((w, h))
}

/// Walks a JPEG's markers to its first start-of-frame and reads the size there.
fn jpeg_size(data: &[u8]) -> Option<(u32, u32)> {
    if data.get(..2)? != [0xFF, 0xD8] {
        return None;
    }
    let mut i = 2;
    loop {
        while *data.get(i)? == 0xFF && *data.get(i + 1)? == 0xFF {
            i += 1;
        }
        if *data.get(i)? != 0xFF {
            return None;
        }
        let marker = *data.get(i + 1)?;
        if marker == 0x01 || (0xD0..=0xD7).contains(&marker) {
            i += 2;
            continue;
        }
        let length = usize::from(u16::from_be_bytes([*data.get(i + 2)?, *data.get(i + 3)?]));
        let start_of_frame = matches!(marker, 0xC0..=0xC3 | 0xC5..=0xC7 | 0xC9..=0xCB | 0xCD..=0xCF);
        if start_of_frame {
            let h = u16::from_be_bytes([*data.get(i + 5)?, *data.get(i + 6)?]);
            let w = u16::from_be_bytes([*data.get(i + 7)?, *data.get(i + 8)?]);
            return Some((u32::from(w), u32::from(h)));
        }
        if marker == 0xD9 || marker == 0xDA || length < 2 {
            return None;
        }
        i += 2 + length;
    }
}

/// The similarity that puts pixel `(u, v)` (v down) at site `(x, y)` (y up) through the
/// two reference points: `[ar, ai, bx, by]` with `x = ar u + ai v + bx` and
/// `y = ai u - ar v + by` (the image drawn north up when `ai` is 0). Points must be inside
/// the image, at least 10 pixels and 0.1 m apart, at 0.1 mm to 10 m per pixel.
pub fn site_from_pixel(points: &[[f64; 4]; 2], width: u32, height: u32) -> Result<[f64; 4], String> {
    for (k, [u, v, x, y]) in points.iter().enumerate() {
        if ![u, v, x, y].iter().all(|c| c.is_finite()) {
            return Err(format!("points[{k}]: must be finite numbers"));
        }
        if !(0.0..=f64::from(width)).contains(u) || !(0.0..=f64::from(height)).contains(v) {
            return Err(format!("points[{k}].pixel: ({u}, {v}) is outside the {width} x {height} image"));
        }
        if x.abs() > MAX_COORDINATE_M || y.abs() > MAX_COORDINATE_M {
            return Err(format!("points[{k}].site: farther than {MAX_COORDINATE_M} m from the site's origin"));
        }
    }
    let [[u1, v1, x1, y1], [u2, v2, x2, y2]] = *points;
    // Complex numbers: site z = a p + b with p = u - i v.
    let (pr, pi) = (u2 - u1, -(v2 - v1));
    let (sr, si) = (x2 - x1, y2 - y1);
    let pixels = pr.hypot(pi);
    let metres = sr.hypot(si);
    if pixels < 10.0 || metres < 0.1 {
        return Err(format!("points: {pixels:.1} pixels and {metres:.2} m apart; need at least 10 pixels and 0.1 m"));
    }
    let scale = metres / pixels;
    if !(1e-4..=10.0).contains(&scale) {
        return Err(format!("points: {scale} m per pixel is not a plan's scale (0.0001..=10)"));
    }
    let d = pr * pr + pi * pi;
    let (ar, ai) = ((sr * pr + si * pi) / d, (si * pr - sr * pi) / d);
    // b = s1 - a p1, p1 = u1 - i v1.
    let (bx, by) = (x1 - (ar * u1 + ai * v1), y1 - (ai * u1 - ar * v1));
    Ok([ar, ai, bx, by])
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn plan(features: Value) -> Value {
        json!({ "type": "FeatureCollection", "features": features })
    }

    #[test]
    fn walls_and_areas_in_site_coordinates_are_a_plan() {
        let p = plan(json!([
            { "type": "Feature", "properties": { "kind": "wall" }, "geometry": { "type": "LineString", "coordinates": [[0, 0], [10.5, 0]] } },
            { "type": "Feature", "properties": null, "geometry": { "type": "Polygon", "coordinates": [[[1, 1], [4, 1], [4, 3], [1, 1]]] } },
            { "type": "Feature", "geometry": { "type": "Point", "coordinates": [2, 2, 0.5] } },
            { "type": "Feature", "properties": {}, "geometry": { "type": "MultiPolygon", "coordinates": [[[[0, 0], [1, 0], [1, 1], [0, 0]]]] } },
        ]));
        assert_eq!(validate(&p, 100), Ok(PlanSize { features: 4, vertices: 11 }));
        assert_eq!(validate(&plan(json!([])), 100), Ok(PlanSize { features: 0, vertices: 0 }));
    }

    #[test]
    fn what_is_not_a_site_plan_is_refused_with_where() {
        let line =
            |coordinates: Value| plan(json!([{ "type": "Feature", "geometry": { "type": "LineString", "coordinates": coordinates } }]));
        let cases = [
            (json!({ "type": "Feature" }), "type"),
            (json!({ "type": "FeatureCollection" }), "features"),
            (plan(json!([{ "type": "Feature", "geometry": { "type": "Circle", "coordinates": [0, 0] } }])), "features[0].geometry.type"),
            (plan(json!([{ "type": "Feature", "properties": 3, "geometry": { "type": "Point", "coordinates": [0, 0] } }])), "properties"),
            (plan(json!([{ "type": "Feature" }])), "features[0].geometry: missing"),
            (line(json!([[0, 0]])), "at least 2"),
            (line(json!([[0, 0], [1, "a"]])), "coordinates[1][1]"),
            (line(json!([[0, 0], [1]])), "coordinates[1]: a position"),
            (line(json!([[0, 0], [-8.5e6, 4.7e6]])), "farther than"),
            (
                plan(json!([{ "type": "Feature", "geometry": { "type": "Polygon", "coordinates": [[[0, 0], [1, 0], [1, 1], [0, 1]]] } }])),
                "end where it starts",
            ),
        ];
        for (p, expect) in cases {
            let err = validate(&p, 100).unwrap_err();
            assert!(err.contains(expect), "{p}: {err}");
        }
        let big = line(json!([[0, 0], [1, 0], [2, 0]]));
        assert!(validate(&big, 2).unwrap_err().contains("more than 2 positions"));
    }

    /// A PNG's first 24 bytes for a `w` x `h` image (what the size check reads).
    fn png_header(w: u32, h: u32) -> Vec<u8> {
        let mut d = vec![0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A, 0, 0, 0, 13];
        d.extend_from_slice(b"IHDR");
        d.extend_from_slice(&w.to_be_bytes());
        d.extend_from_slice(&h.to_be_bytes());
        d
    }

    #[test]
    fn an_image_is_sized_from_its_header_and_placed_by_two_points() {
        assert_eq!(image_size("image/png", &png_header(800, 600)), Ok((800, 600)));
        // SOI, an APP0 of 16 bytes, SOF0: precision 8, height 480, width 640.
        let mut jpeg = vec![0xFF, 0xD8, 0xFF, 0xE0, 0x00, 0x10];
        jpeg.extend_from_slice(&[0; 14]);
        jpeg.extend_from_slice(&[0xFF, 0xC0, 0x00, 0x11, 0x08, 0x01, 0xE0, 0x02, 0x80]);
        assert_eq!(image_size("image/jpeg", &jpeg), Ok((640, 480)));
        assert!(image_size("image/png", b"GIF89a......................").is_err());
        assert!(image_size("image/gif", &png_header(8, 8)).unwrap_err().contains("media_type"));
        assert!(image_size("image/png", &png_header(0, 8)).is_err());
        assert!(image_size("image/jpeg", &[0xFF, 0xD8, 0xFF]).is_err(), "cut short: refused, no panic");

        // 100 px = 5 m, north up: pixel (0, 0) at site (0, 30) and (100, 0) at (5, 30).
        let m = site_from_pixel(&[[0.0, 0.0, 0.0, 30.0], [100.0, 0.0, 5.0, 30.0]], 800, 600).unwrap();
        let at = |u: f64, v: f64| (m[0] * u + m[1] * v + m[2], m[1] * u - m[0] * v + m[3]);
        let (x, y) = at(100.0, 200.0);
        assert!((x - 5.0).abs() < 1e-9 && (y - 20.0).abs() < 1e-9, "v down is y down the site: {x} {y}");
        // Turned 90 degrees: the image's u axis along the site's y.
        let m = site_from_pixel(&[[0.0, 0.0, 10.0, 0.0], [100.0, 0.0, 10.0, 5.0]], 800, 600).unwrap();
        let (x, y) = (m[0] * 0.0 + m[1] * 100.0 + m[2], m[1] * 0.0 - m[0] * 100.0 + m[3]);
        assert!((x - 15.0).abs() < 1e-9 && y.abs() < 1e-9, "{x} {y}");
        for bad in [
            [[0.0, 0.0, 0.0, 0.0], [5.0, 0.0, 5.0, 0.0]],
            [[0.0, 0.0, 0.0, 0.0], [100.0, 0.0, 0.01, 0.0]],
            [[0.0, 0.0, 0.0, 0.0], [900.0, 0.0, 5.0, 0.0]],
            [[0.0, 0.0, 0.0, 0.0], [100.0, 0.0, 5000.0, 0.0]],
            [[0.0, f64::NAN, 0.0, 0.0], [100.0, 0.0, 5.0, 0.0]],
        ] {
            assert!(site_from_pixel(&bad, 800, 600).is_err(), "{bad:?}");
        }
    }
}
