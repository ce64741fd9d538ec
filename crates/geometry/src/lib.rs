//! Planar geometry for touchtrack.
//!
//! This crate owns the mathematics of the plane that every other crate builds on: the SE(2)
//! Lie group ([`Pose2`]) with exact exponential and logarithm maps and analytic Jacobians in the
//! right-perturbation convention (tangent order `x, y, θ`), the object shapes of the paper
//! ([`Shape`]: disc, rectangle, ellipse) and convex polygons ([`Polygon`]) with exact signed
//! distance functions and gradients, the general outline of a pushed object ([`ObjectOutline`]:
//! either of those, corners optionally rounded), a
//! sampled signed-distance grid ([`SdfGrid`]) that reads and writes the paper's SDF JSON, and the
//! limit-surface ratio `c = τ_max / f_max` used by quasi-static pushing, and the wrench of point
//! supports sliding at a twist ([`support_wrench`]: the exact limit surface the simulator and
//! the estimator share). Everything here is
//! hand-written because it is small, performance-critical and must match the spec exactly; small
//! fixed-size linear algebra comes from `nalgebra`.
//!
//! ```
//! use touchtrack_geometry::{Pose2, Shape, Vector2};
//! let a = Pose2::new(1.0, 2.0, 0.5);
//! let b = Pose2::new(-0.3, 0.4, -1.2);
//! // Exp/Log round trip and the relative pose.
//! let back = Pose2::exp(&a.log());
//! assert!((back.x - a.x).abs() < 1e-12 && (back.theta - a.theta).abs() < 1e-12);
//! assert!((a.compose(&a.between(&b)).x - b.x).abs() < 1e-12);
//! // Exact signed distances, positive outside.
//! let disc = Shape::Disc { radius: 0.1 };
//! assert!((disc.sdf(&Vector2::new(0.3, 0.0)) - 0.2).abs() < 1e-12);
//! ```

#![warn(missing_docs)]

mod outline;
mod polygon;
mod pose2;
mod sdf;
mod shape;
mod support;

pub use outline::{ObjectOutline, OutlineBase};
pub use polygon::Polygon;
pub use pose2::{wrap_angle, Matrix2, Matrix3, Pose2, Vector2, Vector3};
pub use sdf::{facing_normal_angle, SdfError, SdfGrid, SdfSample};
pub use shape::{Shape, ShapeKind};
pub use support::{point_velocity, support_wrench};
