//! The contact classes the paper's models are conditioned on.

use serde::{Deserialize, Serialize};
use touchtrack_geometry::{Shape, Vector2};

/// Which kind of contact a tactile image shows (the paper records each as its own dataset:
/// disc 0, rect edges 1, rect corners 2, ellipse 3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum ContactClass {
    /// A disc.
    #[serde(rename = "disc")]
    Disc,
    /// A rectangle, contact away from the vertices.
    #[serde(rename = "rect-edges")]
    RectEdges,
    /// A rectangle, contact within the corner zone of a vertex.
    #[serde(rename = "rect-corners")]
    RectCorners,
    /// An ellipse.
    #[serde(rename = "ellip")]
    Ellip,
}

impl ContactClass {
    /// All classes, in one-hot order.
    pub const ALL: [ContactClass; 4] = [
        ContactClass::Disc,
        ContactClass::RectEdges,
        ContactClass::RectCorners,
        ContactClass::Ellip,
    ];

    /// Index in [`ContactClass::ALL`].
    pub fn index(&self) -> usize {
        match self {
            ContactClass::Disc => 0,
            ContactClass::RectEdges => 1,
            ContactClass::RectCorners => 2,
            ContactClass::Ellip => 3,
        }
    }

    /// The name used in files.
    pub fn name(&self) -> &'static str {
        match self {
            ContactClass::Disc => "disc",
            ContactClass::RectEdges => "rect-edges",
            ContactClass::RectCorners => "rect-corners",
            ContactClass::Ellip => "ellip",
        }
    }

    /// Parses a file name or flag value (also the paper's `rectangle-edges` spellings).
    pub fn parse(s: &str) -> Option<ContactClass> {
        match s {
            "disc" => Some(ContactClass::Disc),
            "rect-edges" | "rectangle-edges" | "rect_edges" => Some(ContactClass::RectEdges),
            "rect-corners" | "rectangle-corners" | "rect_corners" => {
                Some(ContactClass::RectCorners)
            }
            "ellip" | "ellipse" => Some(ContactClass::Ellip),
            _ => None,
        }
    }

    /// The class of a contact at `p` (object frame) on `shape`: the corner-zone rule for
    /// rectangles (ours, for data that does not say).
    pub fn of_contact(shape: &Shape, p: &Vector2) -> ContactClass {
        match *shape {
            Shape::Disc { .. } => ContactClass::Disc,
            Shape::Ellip { .. } => ContactClass::Ellip,
            Shape::Rect { width, height } => {
                let v = Vector2::new(0.5 * width, 0.5 * height);
                let d = Vector2::new(p[0].abs() - v[0], p[1].abs() - v[1]).norm();
                if d < CORNER_ZONE {
                    ContactClass::RectCorners
                } else {
                    ContactClass::RectEdges
                }
            }
        }
    }

    /// Whether a contact on `shape` can be of this class (a disc has no corners).
    pub fn fits(&self, shape: &Shape) -> bool {
        matches!(
            (self, shape),
            (ContactClass::Disc, Shape::Disc { .. })
                | (
                    ContactClass::RectEdges | ContactClass::RectCorners,
                    Shape::Rect { .. }
                )
                | (ContactClass::Ellip, Shape::Ellip { .. })
        )
    }

    /// The class a shape's contacts have when nothing else says (rect: edges).
    pub fn default_for(shape: &Shape) -> ContactClass {
        match shape {
            Shape::Disc { .. } => ContactClass::Disc,
            Shape::Rect { .. } => ContactClass::RectEdges,
            Shape::Ellip { .. } => ContactClass::Ellip,
        }
    }
}

/// A rectangle contact within this distance of a vertex is a corner contact (m).
pub const CORNER_ZONE: f64 = 0.015;
