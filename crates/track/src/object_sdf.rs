//! The object's signed distance for a recording: the dataset's `sdf.json` (read once per
//! process and file version, checked against the recorded shape on every use) or the exact
//! shape.

use crate::{SignedDistance, TrackError};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::SystemTime;
use touchtrack_data::Recording;
use touchtrack_geometry::{SdfError, SdfGrid, Vector2};

/// Grids kept at most; a fit tracks the same few objects' recordings hundreds of times, and
/// parsing a grid's JSON (~1 MB) cost as much as tracking a short recording.
const CACHED_GRIDS: usize = 8;

/// A file's identity for the cache: its length and modification time (a replaced file is
/// read again).
type Version = (u64, Option<SystemTime>);

/// The grids read, by path.
type Grids = HashMap<PathBuf, (Version, Arc<SdfGrid>)>;

fn cache() -> &'static Mutex<Grids> {
    static GRIDS: OnceLock<Mutex<Grids>> = OnceLock::new();
    GRIDS.get_or_init(|| Mutex::new(HashMap::new()))
}

/// The grid at `path`, from the cache when the file has not changed since it was read.
fn read_grid(path: &Path) -> Result<Arc<SdfGrid>, SdfError> {
    let version = std::fs::metadata(path)
        .ok()
        .map(|m| (m.len(), m.modified().ok()));
    if let Some(v) = version {
        let grids = cache().lock().unwrap_or_else(|e| e.into_inner());
        if let Some((cached, grid)) = grids.get(path) {
            if *cached == v {
                return Ok(grid.clone());
            }
        }
    }
    let grid = Arc::new(SdfGrid::read_json(path)?);
    if let Some(v) = version {
        let mut grids = cache().lock().unwrap_or_else(|e| e.into_inner());
        if grids.len() >= CACHED_GRIDS {
            grids.clear();
        }
        grids.insert(path.to_path_buf(), (v, grid.clone()));
    }
    Ok(grid)
}

/// The object's signed distance: the dataset's `sdf.json` when there is one, as the paper's
/// estimator reads it, after checking it against the shape the recording records; the exact
/// shape otherwise.
pub fn object_sdf(seq: &Recording) -> Result<Arc<dyn SignedDistance>, TrackError> {
    let shape = seq.shape;
    let Some(path) = seq.sdf.clone() else {
        return Ok(Arc::new(shape));
    };
    let grid = read_grid(&path).map_err(|e| {
        TrackError::Invalid(format!("{e} (the object SDF of {})", seq.source.display()))
    })?;
    // Agreement inside the grid, away from its border: a grid of another object is an error.
    let (cols, rows) = grid.size();
    let tolerance = 2.0 * grid.resolution() + 1e-3;
    for i in 1..8 {
        for j in 1..8 {
            let p = grid.origin()
                + Vector2::new(
                    grid.resolution() * (cols - 1) as f64 * i as f64 / 8.0,
                    grid.resolution() * (rows - 1) as f64 * j as f64 / 8.0,
                );
            let (exact, _) = shape.sdf_with_gradient(&p);
            let stored = grid.sample(&p).value;
            if (exact - stored).abs() > tolerance {
                return Err(TrackError::Invalid(format!(
                    "{}: the SDF is {stored:.4} m at ({:.3}, {:.3}) but the {} recorded in {} \
                     gives {exact:.4} m: not this object's SDF",
                    path.display(),
                    p.x,
                    p.y,
                    shape.kind().name(),
                    seq.source.display()
                )));
            }
        }
    }
    Ok(grid)
}

#[cfg(test)]
mod tests {
    use super::*;
    use touchtrack_geometry::Shape;

    #[test]
    fn a_grid_is_read_once_and_again_when_its_file_changes() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sdf.json");
        let disc = |r: f64| SdfGrid::from_shape(&Shape::Disc { radius: r }, 0.002, 0.02).unwrap();
        disc(0.05)
            .write_json(&path, touchtrack_io::Overwrite::Refuse)
            .unwrap();
        let first = read_grid(&path).unwrap();
        assert!(
            Arc::ptr_eq(&first, &read_grid(&path).unwrap()),
            "read twice"
        );
        // Another object in its place (another size, so another length): read again.
        std::fs::remove_file(&path).unwrap();
        disc(0.06)
            .write_json(&path, touchtrack_io::Overwrite::Refuse)
            .unwrap();
        let second = read_grid(&path).unwrap();
        assert!(!Arc::ptr_eq(&first, &second));
        assert_eq!(*second, disc(0.06));
        assert!(read_grid(&dir.path().join("missing.json")).is_err());
    }
}
