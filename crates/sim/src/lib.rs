//! The data source of touchtrack: planar pushing sequences with tactile images.
//!
//! This crate owns everything between "a shape and a seed" and "a dataset on disk":
//! quasi-static pushing mechanics ([`mechanics`]: the estimator's ellipsoidal limit surface, or
//! exact support friction from a sampled pressure distribution by maximal dissipation; point
//! contact with friction, the motion cone, a curved and optionally compliant gel pusher or a round probe,
//! substepping with penetration resolution), the worlds that depart from the estimator's model
//! ([`world`]: presets, sampling, kinematic errors, shape error),
//! trajectory planning of pushing sequences with approach, push and retreat phases
//! ([`trajectory`]), a DIGIT-like tactile image renderer ([`sensor`]: penetration map from the gel
//! dome and the object surface, elastic blur, normals, three coloured lights, procedural
//! background, pixel noise), and the records of a simulated sequence in the dataset formats
//! ([`record`]; the formats themselves are `touchtrack-data`'s) whole datasets
//! ([`dataset`]), and pushing logs of a round probe as MIT Push records them ([`push`]). The physics, planner and renderer are hand-written (no crate models pushing,
//! limit surfaces from support distributions, or gel sensors).
//!
//! ```
//! use touchtrack_sim::{push::mit_push_block, simulate_push, PushSpec};
//! // A 99 mm square block pushed by a 4.75 mm probe, as MIT Push records it.
//! let mut spec = PushSpec::mit_push_like(mit_push_block(), 0.00475);
//! spec.distance = (0.02, 0.03);
//! let push = simulate_push(&spec, 7);
//! assert_eq!(push.truth.len(), push.log.tip.len());
//! assert!(push.touching.iter().any(|t| *t), "the probe reaches the block");
//! // The same seed gives the same log.
//! assert_eq!(simulate_push(&spec, 7).log, push.log);
//! ```

#![warn(missing_docs)]

pub mod dataset;
pub mod mechanics;
pub mod push;
pub mod record;
pub mod sensor;
pub mod trajectory;
pub mod world;

pub use dataset::{write_dataset, DatasetSpec, SimError};
pub use mechanics::{Body, ContactMode, PhysicsParams, Pusher, PushingSim, SupportFriction};
pub use push::{simulate_push, PushSpec, PushWorld, SimulatedPush};
pub use sensor::{GelGeometry, RenderParams, TactileRenderer};
pub use trajectory::{simulate_sequence, ContactClass, Frame, Sequence, SequenceConfig};
pub use world::{WorldPreset, WorldRanges, WorldSample};
