//! Small file helpers shared by every format: atomic writes, PNG and JSON IO, pose checks.

use crate::DatasetError;
use image::RgbImage;
use serde::{Deserialize, Serialize};
use std::path::Path;
use touchtrack_geometry::Pose2;

pub(crate) fn invalid(path: &Path, problem: impl Into<String>) -> DatasetError {
    DatasetError::Invalid {
        path: path.to_path_buf(),
        problem: problem.into(),
    }
}

pub(crate) fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> DatasetError + '_ {
    move |source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes bytes atomically into a folder being built (an [`touchtrack_io::OutputDir`]'s
/// staging folder, where replacing is ours to do).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), DatasetError> {
    Ok(touchtrack_io::write_staged(path, bytes)?)
}

/// Writes a PNG atomically.
pub fn write_png(path: &Path, img: &RgbImage) -> Result<(), DatasetError> {
    let mut bytes = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )
    .map_err(|e| DatasetError::Image {
        path: path.to_path_buf(),
        problem: e.to_string(),
    })?;
    write_atomic(path, &bytes)
}

/// Most bytes a JSON file of a dataset or log may have (whole files are held in memory).
pub const MAX_JSON_BYTES: u64 = 256 << 20;

/// Most bytes one PNG image may have.
pub const MAX_PNG_BYTES: u64 = 64 << 20;

/// Largest |x|, |y| of a stored pose (m): a tabletop push stays within metres of its origin,
/// so a larger value is a corrupt row or another unit.
pub const MAX_POSITION_M: f64 = 1000.0;

/// Largest |θ| of a stored pose (rad): unwrapped angles may accumulate turns, not 1e300.
pub const MAX_ANGLE_RAD: f64 = 1e4;

pub(crate) fn input_error(e: touchtrack_io::InputError) -> DatasetError {
    match e {
        touchtrack_io::InputError::Io { path, source } => DatasetError::Io { path, source },
        other => DatasetError::Invalid {
            path: match &other {
                touchtrack_io::InputError::NotRegular { path, .. }
                | touchtrack_io::InputError::TooLarge { path, .. } => path.clone(),
                touchtrack_io::InputError::Io { path, .. } => path.clone(),
            },
            problem: other
                .to_string()
                .split_once(": ")
                .map(|(_, p)| p.to_string())
                .unwrap_or_default(),
        },
    }
}

/// A PNG's bytes (a regular file of at most [`MAX_PNG_BYTES`]).
pub fn read_png_bytes(path: &Path) -> Result<Vec<u8>, DatasetError> {
    touchtrack_io::read_input_file(path, MAX_PNG_BYTES).map_err(input_error)
}

/// Decodes PNG bytes read from `path` as RGB.
pub fn decode_png(path: &Path, bytes: &[u8]) -> Result<RgbImage, DatasetError> {
    let img = image::load_from_memory_with_format(bytes, image::ImageFormat::Png).map_err(|e| {
        DatasetError::Image {
            path: path.to_path_buf(),
            problem: format!("not a readable PNG: {e}"),
        }
    })?;
    Ok(img.to_rgb8())
}

/// Reads a PNG as RGB.
pub fn read_png(path: &Path) -> Result<RgbImage, DatasetError> {
    let bytes = read_png_bytes(path)?;
    decode_png(path, &bytes)
}

/// FNV-1a (64 bit) of `bytes`, as 16 hex digits: the checksum a manifest records per file.
pub fn checksum(bytes: &[u8]) -> String {
    let h = bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ *b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    });
    format!("{h:016x}")
}

pub(crate) fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), DatasetError> {
    let text = serde_json::to_string(value).map_err(|source| DatasetError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    write_atomic(path, text.as_bytes())
}

pub(crate) fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, DatasetError> {
    Ok(read_json_hashed(path)?.0)
}

/// [`read_json`] and the [`checksum`] of the very bytes parsed (for the manifest check).
pub(crate) fn read_json_hashed<T: for<'de> Deserialize<'de>>(
    path: &Path,
) -> Result<(T, String), DatasetError> {
    let bytes = touchtrack_io::read_input_file(path, MAX_JSON_BYTES).map_err(input_error)?;
    let sum = checksum(&bytes);
    let text = String::from_utf8(bytes).map_err(|_| invalid(path, "not UTF-8 text"))?;
    Ok((parse_json(path, &text)?, sum))
}

/// Parses `text` (read from `path`), with errors that name the field and row: Python's
/// `json.dump` writes `NaN` and `Infinity`, which are not JSON, so they are read as `null`
/// and the typed parse then says where the non-finite value sits.
pub(crate) fn parse_json<T: for<'de> Deserialize<'de>>(
    path: &Path,
    text: &str,
) -> Result<T, DatasetError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let cleaned = non_finite_to_null(text);
    let mut de = serde_json::Deserializer::from_str(&cleaned);
    let value: T = match serde_path_to_error::deserialize(&mut de) {
        Ok(v) => v,
        Err(e) => {
            let field = e.path().to_string();
            let inner = e.into_inner();
            if inner.is_syntax() || inner.is_eof() || field.is_empty() || field == "." {
                return Err(DatasetError::Json {
                    path: path.to_path_buf(),
                    source: inner,
                });
            }
            let mut problem = format!("field {field}: {inner}");
            if problem.contains("null") && cleaned.len() != text.len() {
                problem.push_str(" (a NaN or Infinity: JSON numbers must be finite)");
            }
            return Err(invalid(path, problem));
        }
    };
    de.end().map_err(|source| DatasetError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(value)
}

/// `text` with the bare tokens `NaN`, `Infinity` and `-Infinity` (outside strings) replaced
/// by `null`.
pub(crate) fn non_finite_to_null(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let (mut in_string, mut escaped) = (false, false);
    let mut rest = text;
    while let Some(c) = rest.chars().next() {
        if in_string {
            if escaped {
                escaped = false;
            } else if c == '\\' {
                escaped = true;
            } else if c == '"' {
                in_string = false;
            }
        } else if c == '"' {
            in_string = true;
        } else {
            let token = ["-Infinity", "Infinity", "NaN"]
                .into_iter()
                .find(|t| rest.starts_with(t));
            if let Some(t) = token {
                out.push_str("null");
                rest = &rest[t.len()..];
                continue;
            }
        }
        out.push(c);
        rest = &rest[c.len_utf8()..];
    }
    out
}

pub(crate) fn check_poses(
    path: &Path,
    name: &str,
    poses: &[[f64; 3]],
    len: usize,
) -> Result<(), DatasetError> {
    if poses.len() != len {
        return Err(invalid(
            path,
            format!("{name} has {} entries, expected {len}", poses.len()),
        ));
    }
    if let Some(i) = poses.iter().position(|p| p.iter().any(|v| !v.is_finite())) {
        return Err(invalid(path, format!("{name}[{i}] is not finite")));
    }
    let absurd = |p: &[f64; 3]| {
        p[0].abs() > MAX_POSITION_M || p[1].abs() > MAX_POSITION_M || p[2].abs() > MAX_ANGLE_RAD
    };
    if let Some(i) = poses.iter().position(absurd) {
        return Err(invalid(
            path,
            format!(
                "{name}[{i}] = [{}, {}, {}] is beyond {MAX_POSITION_M} m or {MAX_ANGLE_RAD} rad: \
                 a corrupt row or another unit (poses are metres and radians)",
                short_number(poses[i][0]),
                short_number(poses[i][1]),
                short_number(poses[i][2])
            ),
        ));
    }
    Ok(())
}

/// A number for a message: plain when it is short, in scientific notation when plain would
/// be long (Rust prints 1e300 with 301 digits).
pub fn short_number(v: f64) -> String {
    let plain = format!("{v}");
    if plain.len() <= 16 {
        plain
    } else {
        format!("{v:.4e}")
    }
}

/// `[x, y, θ]` of a pose, as the files store it.
pub fn pose3(p: &Pose2) -> [f64; 3] {
    [p.x, p.y, p.theta]
}

/// The pose of a stored `[x, y, θ]`.
pub fn pose_of(p: &[f64; 3]) -> Pose2 {
    Pose2::new(p[0], p[1], p[2])
}
