//! The one description of a pushed object, as every file stores it: a gel dataset's
//! `object.json` (shape, size, and what a paper-layout recording does not say in its poses —
//! the contact class, the image rate, the sensor's stated noise) and a push log's `"object"`
//! (shape, size, polygon vertices, corner rounding).
//!
//! Shape names are ours or the paper's (`disc`, `rect` | `rectangle`, `ellip` | `ellipse`,
//! `polygon` | `poly`); sizes are full extents in metres: `{"shape": "rectangle", "size_m":
//! [0.2363, 0.1579], "contact_class": "rect-edges"}`, `{"shape": "disc", "radius_m": 0.088}`,
//! `{"shape": "ellipse", "axes_m": [0.1638, 0.2428]}`, `{"shape": "polygon", "vertices_m":
//! [[x, y], …], "corner_radius_m": 0.003}`. Unknown keys are refused: a misspelt size would
//! otherwise be a silently missing one.

use crate::files::{invalid, read_json_hashed, write_json};
use crate::{ContactClass, DatasetError};
use serde::{Deserialize, Serialize};
use std::path::Path;
use touchtrack_geometry::{ObjectOutline, OutlineBase, Polygon, Shape, Vector2};

/// File name of a gel dataset's object description.
pub const OBJECT_FILE: &str = "object.json";

/// A pushed object: its outline, and for a gel recording what its images are of.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectDescription {
    /// Shape name: `disc`, `rect`, `ellip` or `polygon` (or the paper's spellings).
    pub shape: String,
    /// Rectangle: full width and height (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub size_m: Option<[f64; 2]>,
    /// Disc: radius (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius_m: Option<f64>,
    /// Ellipse: full axes along x and y (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axes_m: Option<[f64; 2]>,
    /// Polygon vertices `[[x, y], …]` (m, object frame, either winding).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vertices_m: Option<Vec<[f64; 2]>>,
    /// Corner rounding radius (m; rectangles and polygons).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub corner_radius_m: Option<f64>,
    /// Gel recordings: the contact class of every image, when the recording is of one class.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contact_class: Option<String>,
    /// Gel recordings: the image rate (Hz); the paper's 30 when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rate_hz: Option<f64>,
    /// Gel recordings: the stated noise (std) of the sensor poses `[xy (m), θ (rad)]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensor_noise: Option<[f64; 2]>,
}

impl ObjectDescription {
    /// A disc of radius `r` (m).
    pub fn disc(r: f64) -> Self {
        Self::named("disc").with(|d| d.radius_m = Some(r))
    }

    /// A rectangle of full width and height (m).
    pub fn rect(width: f64, height: f64) -> Self {
        Self::named("rect").with(|d| d.size_m = Some([width, height]))
    }

    /// An ellipse of full axes along x and y (m).
    pub fn ellipse(x: f64, y: f64) -> Self {
        Self::named("ellip").with(|d| d.axes_m = Some([x, y]))
    }

    /// A polygon with these vertices (m, object frame).
    pub fn polygon(vertices: Vec<[f64; 2]>) -> Self {
        Self::named("polygon").with(|d| d.vertices_m = Some(vertices))
    }

    /// The same object with its corners rounded to radius `r` (m).
    pub fn with_corner_radius(self, r: f64) -> Self {
        self.with(|d| d.corner_radius_m = Some(r))
    }

    /// The same object with its images all of contact class `class`.
    pub fn with_contact_class(self, class: ContactClass) -> Self {
        self.with(|d| d.contact_class = Some(class.name().to_string()))
    }

    fn named(shape: &str) -> Self {
        Self {
            shape: shape.to_string(),
            ..Self::default()
        }
    }

    fn with(mut self, f: impl FnOnce(&mut Self)) -> Self {
        f(&mut self);
        self
    }

    /// The description of a paper shape.
    pub fn of_shape(shape: &Shape, contact_class: Option<ContactClass>) -> Self {
        let d = match *shape {
            Shape::Disc { radius } => Self::disc(radius),
            Shape::Rect { width, height } => Self::rect(width, height),
            Shape::Ellip { width, height } => Self::ellipse(width, height),
        };
        match contact_class {
            Some(c) => d.with_contact_class(c),
            None => d,
        }
    }

    /// The description of an outline (a paper shape or a polygon, rounded or not).
    pub fn of_outline(outline: &ObjectOutline) -> Self {
        let d = match outline.base() {
            OutlineBase::Polygon(p) => {
                Self::polygon(p.vertices().iter().map(|v| [v[0], v[1]]).collect())
            }
            OutlineBase::Shape(s) => Self::of_shape(s, None),
        };
        match outline.corner_radius() {
            r if r > 0.0 => d.with_corner_radius(r),
            _ => d,
        }
    }

    fn is_polygon(&self) -> bool {
        matches!(self.shape.as_str(), "polygon" | "poly")
    }

    /// The paper shape it describes (a gel dataset's objects are discs, rectangles and
    /// ellipses with sharp corners), or what is wrong with it.
    pub fn shape(&self) -> Result<Shape, String> {
        if self.is_polygon() || self.corner_radius_m.is_some_and(|r| r > 0.0) {
            return Err(format!(
                "a {} with rounded corners or vertices is a push-log object; a gel dataset's \
                 object is a disc, rect or ellip",
                self.shape
            ));
        }
        parse_shape(&self.shape, self.size_m, self.radius_m, self.axes_m)
    }

    /// The outline it describes, or what is wrong with it.
    pub fn outline(&self) -> Result<ObjectOutline, String> {
        let base = if self.is_polygon() {
            let v = self
                .vertices_m
                .as_ref()
                .ok_or("a polygon needs vertices_m [[x, y], …]")?;
            let pts: Vec<Vector2> = v.iter().map(|p| Vector2::new(p[0], p[1])).collect();
            OutlineBase::Polygon(Polygon::new(&pts)?)
        } else {
            OutlineBase::Shape(
                parse_shape(&self.shape, self.size_m, self.radius_m, self.axes_m)
                    .map_err(|e| e.replace("ellip or ellipse)", "ellip or ellipse, polygon)"))?,
            )
        };
        ObjectOutline::rounded(base, self.corner_radius_m.unwrap_or(0.0))
    }

    /// Its contact class, when given.
    pub fn contact_class(&self) -> Result<Option<ContactClass>, String> {
        self.contact_class
            .as_deref()
            .map(|c| {
                ContactClass::parse(c).ok_or_else(|| {
                    format!("unknown contact_class {c:?} (disc, rect-edges, rect-corners, ellip)")
                })
            })
            .transpose()
    }

    /// The fields only a gel recording has, when a push log's object carries one.
    pub(crate) fn gel_only_field(&self) -> Option<&'static str> {
        [
            ("contact_class", self.contact_class.is_some()),
            ("rate_hz", self.rate_hz.is_some()),
            ("sensor_noise", self.sensor_noise.is_some()),
        ]
        .into_iter()
        .find_map(|(name, set)| set.then_some(name))
    }

    /// Reads and checks a gel dataset's `object.json`.
    pub fn read(path: &Path) -> Result<Self, DatasetError> {
        Ok(Self::read_hashed(path)?.0)
    }

    /// [`ObjectDescription::read`] and the checksum of the bytes read.
    pub fn read_hashed(path: &Path) -> Result<(Self, String), DatasetError> {
        let (f, sum): (Self, String) = read_json_hashed(path)?;
        let shape = f.shape().map_err(|p| invalid(path, p))?;
        if let Some(c) = f.contact_class().map_err(|p| invalid(path, p))? {
            if !c.fits(&shape) {
                let fitting: Vec<&str> = ContactClass::ALL
                    .iter()
                    .filter(|k| k.fits(&shape))
                    .map(|k| k.name())
                    .collect();
                return Err(invalid(
                    path,
                    format!(
                        "contact_class {:?} cannot occur on a {} (its classes: {})",
                        c.name(),
                        f.shape,
                        fitting.join(", ")
                    ),
                ));
            }
        }
        if let Some(r) = f.rate_hz.filter(|r| !(r.is_finite() && *r > 0.0)) {
            return Err(invalid(
                path,
                format!("rate_hz is {r}: expected a positive number"),
            ));
        }
        Ok((f, sum))
    }

    /// Writes it as `object.json` (atomically).
    pub fn write(&self, path: &Path) -> Result<(), DatasetError> {
        write_json(path, self)
    }
}

/// A shape from its name and the size field that goes with it.
pub fn parse_shape(
    name: &str,
    size_m: Option<[f64; 2]>,
    radius_m: Option<f64>,
    axes_m: Option<[f64; 2]>,
) -> Result<Shape, String> {
    let shape = match name {
        "disc" => Shape::Disc {
            radius: radius_m.ok_or("a disc needs radius_m")?,
        },
        "rect" | "rectangle" => {
            let [width, height] = size_m.ok_or("a rectangle needs size_m [width, height]")?;
            Shape::Rect { width, height }
        }
        "ellip" | "ellipse" => {
            let [width, height] = axes_m.ok_or("an ellipse needs axes_m [x, y] (full axes)")?;
            Shape::Ellip { width, height }
        }
        other => {
            return Err(format!(
                "unknown shape {other:?} (disc, rect or rectangle, ellip or ellipse)"
            ))
        }
    };
    if !shape.is_valid() {
        return Err(format!(
            "a {name}'s dimensions must be finite and > 0 (metres)"
        ));
    }
    Ok(shape)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_round_trips_and_keeps_the_files_shape() {
        let d = ObjectDescription::rect(0.2, 0.1).with_contact_class(ContactClass::RectEdges);
        let text = serde_json::to_string(&d).expect("serialise");
        assert_eq!(
            text,
            r#"{"shape":"rect","size_m":[0.2,0.1],"contact_class":"rect-edges"}"#
        );
        let back: ObjectDescription = serde_json::from_str(&text).expect("parse");
        assert_eq!(back, d);
    }

    #[test]
    fn outline_and_description_round_trip() {
        let poly = ObjectDescription::polygon(vec![[0.0, 0.0], [0.1, 0.0], [0.0, 0.1]])
            .with_corner_radius(0.005);
        let outline = poly.outline().expect("a valid triangle");
        assert_eq!(ObjectDescription::of_outline(&outline), poly);
        let disc = ObjectDescription::disc(0.05);
        let o = disc.outline().expect("a valid disc");
        assert_eq!(ObjectDescription::of_outline(&o), disc);
        assert_eq!(disc.shape(), Ok(Shape::Disc { radius: 0.05 }));
    }

    #[test]
    fn bad_descriptions_say_what_is_wrong() {
        let typo: Result<ObjectDescription, _> =
            serde_json::from_str(r#"{"shape": "disc", "radius": 0.05}"#);
        assert!(typo.is_err(), "an unknown key is refused");
        let no_size = ObjectDescription::named("rect");
        assert!(no_size.shape().unwrap_err().contains("size_m"));
        let poly = ObjectDescription::polygon(vec![[0.0, 0.0], [0.1, 0.0], [0.0, 0.1]]);
        assert!(poly.shape().unwrap_err().contains("push-log object"));
        let negative = ObjectDescription::disc(-1.0);
        assert!(negative.outline().unwrap_err().contains("> 0"));
        let class = ObjectDescription {
            contact_class: Some("edge".into()),
            ..ObjectDescription::disc(0.05)
        };
        assert!(class.contact_class().unwrap_err().contains("unknown"));
        assert_eq!(class.gel_only_field(), Some("contact_class"));
    }

    #[test]
    fn an_object_json_is_checked_and_its_errors_name_the_file() {
        let dir = tempfile::tempdir().expect("a temporary folder");
        let path = dir.path().join(OBJECT_FILE);
        let good = ObjectDescription::ellipse(0.16, 0.24).with_contact_class(ContactClass::Ellip);
        good.write(&path).expect("written");
        assert_eq!(ObjectDescription::read(&path).expect("read back"), good);
        for (text, needle) in [
            (
                r#"{"shape": "polygon", "vertices_m": [[0, 0], [0.1, 0], [0, 0.1]]}"#,
                "push-log object",
            ),
            (
                r#"{"shape": "disc", "radius_m": 0.05, "contact_class": "rect-edges"}"#,
                "cannot occur",
            ),
            (
                r#"{"shape": "disc", "radius_m": 0.05, "rate_hz": -30}"#,
                "rate_hz",
            ),
            (r#"{"shape": "disc", "radius": 0.05}"#, "radius"),
        ] {
            std::fs::write(&path, text).expect("written");
            let e = ObjectDescription::read(&path).expect_err(text).to_string();
            assert!(e.contains(OBJECT_FILE) && e.contains(needle), "{text}: {e}");
        }
    }
}
