//! Variables and the container of their current values.

use crate::{GraphError, Key, Matrix, Vector};
use std::collections::BTreeMap;
use touchtrack_geometry::{Pose2, Vector3};

/// An estimated quantity: a manifold element with a retraction and a local coordinate map.
#[derive(Clone, Debug, PartialEq)]
pub enum Variable {
    /// An SE(2) pose (tangent dimension 3).
    Pose2(Pose2),
    /// A plain vector (tangent dimension = length).
    Vector(Vector),
}

impl Variable {
    /// Tangent-space dimension.
    pub fn dim(&self) -> usize {
        match self {
            Variable::Pose2(_) => 3,
            Variable::Vector(v) => v.len(),
        }
    }

    /// `self ⊕ δ`: `x·Exp(δ)` for poses, `x + δ` for vectors.
    pub fn retract(&self, delta: &[f64]) -> Variable {
        match self {
            Variable::Pose2(p) => {
                Variable::Pose2(p.retract(&Vector3::new(delta[0], delta[1], delta[2])))
            }
            Variable::Vector(v) => Variable::Vector(v + Vector::from_column_slice(delta)),
        }
    }

    /// `self ⊖ other` in the tangent space at `self`, with Jacobians with respect to both.
    /// Errors if the two are of different kinds or sizes.
    pub fn local_with_jacobians(&self, other: &Variable) -> Option<(Vector, Matrix, Matrix)> {
        match (self, other) {
            (Variable::Pose2(a), Variable::Pose2(b)) => {
                let (xi, ja, jb) = a.local_with_jacobians(b);
                Some((
                    Vector::from_column_slice(xi.as_slice()),
                    Matrix::from_iterator(3, 3, ja.iter().copied()),
                    Matrix::from_iterator(3, 3, jb.iter().copied()),
                ))
            }
            (Variable::Vector(a), Variable::Vector(b)) if a.len() == b.len() => {
                let n = a.len();
                Some((b - a, -Matrix::identity(n, n), Matrix::identity(n, n)))
            }
            _ => None,
        }
    }

    /// True when every component is finite.
    pub fn is_finite(&self) -> bool {
        match self {
            Variable::Pose2(p) => p.is_finite(),
            Variable::Vector(v) => v.iter().all(|x| x.is_finite()),
        }
    }

    /// The pose, if this is one.
    pub fn as_pose2(&self) -> Option<&Pose2> {
        match self {
            Variable::Pose2(p) => Some(p),
            Variable::Vector(_) => None,
        }
    }

    /// The pose, or a [`GraphError::WrongVariable`] naming `key` (for factors' `evaluate`).
    pub fn pose2_for(&self, key: Key) -> Result<Pose2, GraphError> {
        self.as_pose2()
            .copied()
            .ok_or_else(|| GraphError::WrongVariable {
                key,
                expected: "Pose2".into(),
            })
    }

    /// The vector, if this is one.
    pub fn as_vector(&self) -> Option<&Vector> {
        match self {
            Variable::Vector(v) => Some(v),
            Variable::Pose2(_) => None,
        }
    }

    /// A short name of the kind, for error messages.
    pub fn kind_name(&self) -> String {
        match self {
            Variable::Pose2(_) => "Pose2".into(),
            Variable::Vector(v) => format!("Vector{}", v.len()),
        }
    }
}

impl FromIterator<(Key, Variable)> for Values {
    fn from_iter<I: IntoIterator<Item = (Key, Variable)>>(iter: I) -> Self {
        Values {
            map: iter.into_iter().collect(),
        }
    }
}

impl From<Pose2> for Variable {
    fn from(p: Pose2) -> Self {
        Variable::Pose2(p)
    }
}

/// Current values of variables, ordered by key (iteration order is deterministic).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Values {
    map: BTreeMap<Key, Variable>,
}

impl Values {
    /// An empty container.
    pub fn new() -> Self {
        Self::default()
    }

    /// Inserts or replaces a value.
    pub fn insert(&mut self, key: Key, value: impl Into<Variable>) {
        self.map.insert(key, value.into());
    }

    /// The value of `key`.
    pub fn get(&self, key: Key) -> Option<&Variable> {
        self.map.get(&key)
    }

    /// The pose at `key`, if present and a pose.
    pub fn pose2(&self, key: Key) -> Option<Pose2> {
        self.map.get(&key).and_then(|v| v.as_pose2().copied())
    }

    /// Removes a value.
    pub fn remove(&mut self, key: Key) -> Option<Variable> {
        self.map.remove(&key)
    }

    /// True if `key` has a value.
    pub fn contains(&self, key: Key) -> bool {
        self.map.contains_key(&key)
    }

    /// Number of values.
    pub fn len(&self) -> usize {
        self.map.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.map.is_empty()
    }

    /// Iterates in key order.
    pub fn iter(&self) -> impl Iterator<Item = (Key, &Variable)> {
        self.map.iter().map(|(k, v)| (*k, v))
    }

    /// Keys in order.
    pub fn keys(&self) -> impl Iterator<Item = Key> + '_ {
        self.map.keys().copied()
    }

    /// Errors on the first non-finite value.
    pub fn check_finite(&self) -> Result<(), GraphError> {
        match self.map.iter().find(|(_, v)| !v.is_finite()) {
            Some((k, _)) => Err(GraphError::NonFinite {
                what: format!("value of variable {k}"),
            }),
            None => Ok(()),
        }
    }
}
