//! Nonlinear least squares on factor graphs, in GTSAM's vocabulary.
//!
//! This crate owns the generic estimation machinery and knows nothing of touch: [`Key`]s and
//! [`Variable`]s (SE(2) poses and plain vectors) held in [`Values`]; the [`Factor`] trait (a
//! residual with analytic Jacobian blocks) with [`PriorFactor`] and [`BetweenFactor`]; Gaussian
//! [`NoiseModel`]s with optional [`RobustKernel`]s; a [`FactorGraph`]; linearisation into a sparse
//! block Hessian ordered by approximate minimum degree, factorised by `faer`'s sparse Cholesky with
//! the symbolic analysis done once and reused across iterations; the batch optimisers
//! [`GaussNewton`] and [`LevenbergMarquardt`]; the incremental solver [`Isam2`] (a Bayes tree with
//! fluid relinearisation and partial state updates, iSAM2-class, whose estimate is kept current
//! where the solution changed so no update costs O(graph)), variables dropped by
//! marginalisation ([`LinearContainerFactor`]) or conditioning ([`ConditionedFactor`]), and the
//! [`FixedLagSmoother`] on top of it; the derivative of a loss of a minimiser with respect to
//! the factors' noise scales by implicit differentiation ([`noise_scale_sensitivity`]); and
//! reading / writing g2o pose graphs ([`g2o`]). The block-Hessian assembly, the
//! optimiser loops and the whole Bayes tree (no crate has an incremental solver) are written
//! here, on `faer`'s sparse Cholesky, AMD ordering and dense kernels.
//!
//! ```
//! use touchtrack_geometry::Pose2;
//! use touchtrack_graph::{
//!     BetweenFactor, FactorGraph, Key, LevenbergMarquardt, NoiseModel, Optimizer, PriorFactor,
//!     Values,
//! };
//! let noise = NoiseModel::isotropic(3, 0.1)?;
//! let mut graph = FactorGraph::new();
//! graph.add(PriorFactor::new(Key(0), Pose2::identity(), noise.clone())?);
//! graph.add(BetweenFactor::new(Key(0), Key(1), Pose2::new(1.0, 0.0, 0.0), noise)?);
//! let mut initial = Values::new();
//! initial.insert(Key(0), Pose2::new(0.1, -0.1, 0.05));
//! initial.insert(Key(1), Pose2::new(0.9, 0.2, 0.0));
//! let result = LevenbergMarquardt::default().optimize(&graph, &initial)?;
//! let x1 = result.values.pose2(Key(1)).expect("solved");
//! assert!((x1.x - 1.0).abs() < 1e-6 && x1.y.abs() < 1e-6);
//! # Ok::<(), touchtrack_graph::GraphError>(())
//! ```

#![warn(missing_docs)]

mod conditioned;
mod error;
mod factor;
mod factors;
mod fixed_lag;
pub mod g2o;
mod graph;
mod hash;
mod isam2;
mod key;
mod linear_container;
mod noise;
pub mod numerical;
mod optimizer;
pub mod replay;
mod sensitivity;
mod sparse;
#[cfg(feature = "synthetic")]
pub mod synthetic;
mod values;

pub use conditioned::ConditionedFactor;
pub use error::GraphError;
pub use factor::Factor;
pub use factors::{BetweenFactor, PriorFactor, VectorBetweenFactor};
pub use fixed_lag::{FixedLagReport, FixedLagSmoother};
pub use graph::FactorGraph;
pub use isam2::{FactorId, Isam2, Isam2Params, TopOrdering, UpdateProfile, UpdateReport};
pub use key::Key;
pub use linear_container::LinearContainerFactor;
pub use noise::{NoiseModel, RobustKernel};
pub use optimizer::{
    GaussNewton, GaussNewtonParams, IterationInfo, LevenbergMarquardt, LevenbergMarquardtParams,
    OptimizationResult, Optimizer,
};
pub use sensitivity::noise_scale_sensitivity;
pub use values::{Values, Variable};

/// Dynamic matrix type used for Jacobian blocks.
pub type Matrix = nalgebra::DMatrix<f64>;
/// Dynamic vector type used for residuals and tangent vectors.
pub type Vector = nalgebra::DVector<f64>;
