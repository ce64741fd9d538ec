//! `track-log` (track recorded pushes against their motion capture) and `simulate-push` (write
//! simulated pushes in the MIT Push and push-log formats).

mod flags;
mod outputs;
mod simulate;
mod track;

pub use flags::*;
use outputs::*;
pub use simulate::*;
pub use track::*;
