//! Sampled signed distance fields in the paper's JSON layout.

use crate::pose2::{wrap_angle, Pose2, Vector2};
use crate::shape::Shape;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Errors reading, writing or building an [`SdfGrid`].
#[derive(Debug, thiserror::Error)]
pub enum SdfError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not valid SDF JSON.
    #[error("{path}: not a valid SDF JSON file: {source}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: serde_json::Error,
    },
    /// The output cannot be written safely.
    #[error(transparent)]
    Output(#[from] touchtrack_io::OutputError),
    /// The grid's contents are inconsistent.
    #[error("{path}: {problem}")]
    Invalid {
        /// The file (or `<memory>`).
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
}

/// One lookup of an [`SdfGrid`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SdfSample {
    /// Interpolated signed distance (m).
    pub value: f64,
    /// Gradient of the interpolant.
    pub gradient: Vector2,
    /// False when the query lay outside the grid: the point was clamped to the border and
    /// `value` includes the distance from the border (a conservative over-estimate outside).
    pub inside_grid: bool,
}

/// The paper's SDF JSON file layout (docs/design.md §4).
#[derive(Serialize, Deserialize)]
struct SdfJson {
    grid_res: f64,
    grid_size_x: usize,
    grid_size_y: usize,
    grid_origin_x: f64,
    grid_origin_y: f64,
    grid_data: Vec<Vec<f64>>,
}

/// A regular grid of signed distances with bilinear interpolation.
///
/// Cell `(row, col)` holds the distance at `(origin_x + col·res, origin_y + row·res)`.
/// Queries outside the grid are clamped to the border and flagged ([`SdfSample::inside_grid`]);
/// the distance from the clamped point is added so the value keeps growing away from the object.
#[derive(Clone, Debug, PartialEq)]
pub struct SdfGrid {
    res: f64,
    cols: usize,
    rows: usize,
    origin: Vector2,
    data: Vec<f64>, // row-major
}

impl SdfGrid {
    /// Samples a shape on a grid of spacing `res` covering its bounding box plus `margin`.
    pub fn from_shape(shape: &Shape, res: f64, margin: f64) -> Result<SdfGrid, SdfError> {
        let mem = PathBuf::from("<memory>");
        if !(res.is_finite()
            && res > 0.0
            && margin.is_finite()
            && margin >= 0.0
            && shape.is_valid())
        {
            return Err(SdfError::Invalid {
                path: mem,
                problem: format!(
                    "invalid grid request: res {res}, margin {margin}, shape {shape:?}"
                ),
            });
        }
        let h = shape.half_extents();
        let origin = Vector2::new(-h[0] - margin, -h[1] - margin);
        let cols = ((2.0 * (h[0] + margin)) / res).ceil() as usize + 1;
        let rows = ((2.0 * (h[1] + margin)) / res).ceil() as usize + 1;
        let mut data = Vec::with_capacity(rows * cols);
        for r in 0..rows {
            for c in 0..cols {
                let p = origin + Vector2::new(c as f64 * res, r as f64 * res);
                data.push(shape.sdf(&p));
            }
        }
        Ok(SdfGrid {
            res,
            cols,
            rows,
            origin,
            data,
        })
    }

    /// Grid spacing (m).
    pub fn resolution(&self) -> f64 {
        self.res
    }

    /// `(columns, rows)`.
    pub fn size(&self) -> (usize, usize) {
        (self.cols, self.rows)
    }

    /// World position of cell (0, 0).
    pub fn origin(&self) -> Vector2 {
        self.origin
    }

    /// Value stored at `(row, col)`.
    pub fn cell(&self, row: usize, col: usize) -> Option<f64> {
        (row < self.rows && col < self.cols).then(|| self.data[row * self.cols + col])
    }

    /// Bilinear lookup with gradient.
    pub fn sample(&self, p: &Vector2) -> SdfSample {
        let max_x = (self.cols - 1) as f64 * self.res;
        let max_y = (self.rows - 1) as f64 * self.res;
        let local = p - self.origin;
        let cx = local[0].clamp(0.0, max_x);
        let cy = local[1].clamp(0.0, max_y);
        let outside = Vector2::new(local[0] - cx, local[1] - cy);
        let inside_grid = outside[0] == 0.0 && outside[1] == 0.0 && p.iter().all(|v| v.is_finite());
        let fx = cx / self.res;
        let fy = cy / self.res;
        let c0 = (fx.floor() as usize).min(self.cols.saturating_sub(2));
        let r0 = (fy.floor() as usize).min(self.rows.saturating_sub(2));
        let c1 = (c0 + 1).min(self.cols - 1);
        let r1 = (r0 + 1).min(self.rows - 1);
        let tx = (fx - c0 as f64).clamp(0.0, 1.0);
        let ty = (fy - r0 as f64).clamp(0.0, 1.0);
        let v00 = self.data[r0 * self.cols + c0];
        let v01 = self.data[r0 * self.cols + c1];
        let v10 = self.data[r1 * self.cols + c0];
        let v11 = self.data[r1 * self.cols + c1];
        let value = (1.0 - ty) * ((1.0 - tx) * v00 + tx * v01) + ty * ((1.0 - tx) * v10 + tx * v11);
        let dvdx = ((1.0 - ty) * (v01 - v00) + ty * (v11 - v10)) / self.res;
        let dvdy = ((1.0 - tx) * (v10 - v00) + tx * (v11 - v01)) / self.res;
        let mut gradient = Vector2::new(dvdx, dvdy);
        let mut value = value;
        if !inside_grid {
            let d = outside.norm();
            if d > 0.0 && d.is_finite() {
                value += d;
                gradient = outside / d;
            }
        }
        SdfSample {
            value,
            gradient,
            inside_grid,
        }
    }

    /// Reads the paper's SDF JSON.
    pub fn read_json(path: &Path) -> Result<SdfGrid, SdfError> {
        // An SDF grid is a few MB; a device or a huge file is refused before reading.
        let text = touchtrack_io::read_input_text(path, 512 << 20).map_err(|e| SdfError::Io {
            path: path.to_path_buf(),
            source: e.into_io(),
        })?;
        let raw: SdfJson = serde_json::from_str(&text).map_err(|source| SdfError::Json {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_json(raw, path)
    }

    fn from_json(raw: SdfJson, path: &Path) -> Result<SdfGrid, SdfError> {
        let bad = |problem: String| SdfError::Invalid {
            path: path.to_path_buf(),
            problem,
        };
        if !(raw.grid_res.is_finite() && raw.grid_res > 0.0) {
            return Err(bad(format!(
                "grid_res must be positive and finite, got {}",
                raw.grid_res
            )));
        }
        if !raw.grid_origin_x.is_finite() || !raw.grid_origin_y.is_finite() {
            return Err(bad("grid origin is not finite".into()));
        }
        if raw.grid_size_x < 2 || raw.grid_size_y < 2 {
            return Err(bad(format!(
                "grid must be at least 2×2, got {}×{}",
                raw.grid_size_x, raw.grid_size_y
            )));
        }
        if raw.grid_data.len() != raw.grid_size_y {
            return Err(bad(format!(
                "grid_data has {} rows but grid_size_y is {}",
                raw.grid_data.len(),
                raw.grid_size_y
            )));
        }
        // Sized by the data actually given, never by the declared sizes (which may be huge).
        let mut data = Vec::with_capacity(raw.grid_data.iter().map(Vec::len).sum());
        for (r, row) in raw.grid_data.iter().enumerate() {
            if row.len() != raw.grid_size_x {
                return Err(bad(format!(
                    "grid_data row {r} has {} columns but grid_size_x is {}",
                    row.len(),
                    raw.grid_size_x
                )));
            }
            if let Some(c) = row.iter().position(|v| !v.is_finite()) {
                return Err(bad(format!("grid_data[{r}][{c}] is not finite")));
            }
            data.extend_from_slice(row);
        }
        Ok(SdfGrid {
            res: raw.grid_res,
            cols: raw.grid_size_x,
            rows: raw.grid_size_y,
            origin: Vector2::new(raw.grid_origin_x, raw.grid_origin_y),
            data,
        })
    }

    /// Writes the paper's SDF JSON atomically (temporary file, then rename).
    pub fn write_json(
        &self,
        path: &Path,
        overwrite: touchtrack_io::Overwrite,
    ) -> Result<(), SdfError> {
        let raw = SdfJson {
            grid_res: self.res,
            grid_size_x: self.cols,
            grid_size_y: self.rows,
            grid_origin_x: self.origin[0],
            grid_origin_y: self.origin[1],
            grid_data: self.data.chunks(self.cols).map(|c| c.to_vec()).collect(),
        };
        let text = serde_json::to_string(&raw).map_err(|source| SdfError::Json {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(touchtrack_io::write_file(path, text.as_bytes(), overwrite)?)
    }
}

/// The angle, in a sensor's frame, of the surface normal it faces: the outward normal
/// `gradient` (object frame) of the surface point nearest the sensor, turned by π (the sensor
/// looks into the surface), seen from the sensor at `sensor_in_object`.
pub fn facing_normal_angle(gradient: &Vector2, sensor_in_object: &Pose2) -> f64 {
    wrap_angle(gradient.y.atan2(gradient.x) - std::f64::consts::PI - sensor_in_object.theta)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_matches_shape_and_round_trips() {
        let shape = Shape::PAPER_RECT;
        let g = SdfGrid::from_shape(&shape, 0.002, 0.05).unwrap();
        for &(x, y) in &[(0.15, 0.0), (0.0, -0.1), (0.05, 0.05), (0.13, 0.09)] {
            let p = Vector2::new(x, y);
            let s = g.sample(&p);
            assert!(s.inside_grid);
            assert!((s.value - shape.sdf(&p)).abs() < 2e-3, "{x} {y}");
        }
        let dir = std::env::temp_dir().join(format!("tt-sdf-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("rect.json");
        g.write_json(&f, touchtrack_io::Overwrite::Refuse).unwrap();
        let back = SdfGrid::read_json(&f).unwrap();
        assert_eq!(g, back);
        std::fs::write(&f, "{\"grid_res\": 0.1").unwrap();
        let err = SdfGrid::read_json(&f).unwrap_err().to_string();
        assert!(err.contains("rect.json"), "{err}");
        std::fs::write(
            &f,
            r#"{"grid_res":0.1,"grid_size_x":3,"grid_size_y":2,"grid_origin_x":0,"grid_origin_y":0,"grid_data":[[0,1,2],[0,1]]}"#,
        )
        .unwrap();
        let err = SdfGrid::read_json(&f).unwrap_err().to_string();
        assert!(err.contains("row 1"), "{err}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn outside_query_is_clamped_and_flagged() {
        let g = SdfGrid::from_shape(&Shape::PAPER_DISC, 0.005, 0.02).unwrap();
        let s = g.sample(&Vector2::new(1.0, 0.0));
        assert!(!s.inside_grid);
        assert!(s.value > 0.8 && s.value.is_finite());
        assert!(s.gradient[0] > 0.99);
        let s = g.sample(&Vector2::new(f64::NAN, 0.0));
        assert!(!s.inside_grid);
    }

    #[test]
    fn gradient_matches_finite_difference() {
        let g = SdfGrid::from_shape(&Shape::PAPER_ELLIP, 0.003, 0.03).unwrap();
        let p = Vector2::new(0.0712, -0.0331);
        let s = g.sample(&p);
        let h = 1e-7;
        let fx = (g.sample(&(p + Vector2::new(h, 0.0))).value
            - g.sample(&(p - Vector2::new(h, 0.0))).value)
            / (2.0 * h);
        let fy = (g.sample(&(p + Vector2::new(0.0, h))).value
            - g.sample(&(p - Vector2::new(0.0, h))).value)
            / (2.0 * h);
        assert!((fx - s.gradient[0]).abs() < 1e-5 && (fy - s.gradient[1]).abs() < 1e-5);
    }
}
