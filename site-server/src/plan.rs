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
        let mut first_last = Vec::with_capacity(2);
        for (i, p) in items.iter().enumerate() {
            let xy = position(p, &format!("{at}[{i}]"))?;
            if i == 0 || i + 1 == items.len() {
                first_last.push(xy);
            }
        }
        if rings && first_last.first() != first_last.last() {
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
}
