//! What an [`Isam2`](super::Isam2) is given and what it reports: parameters, factor handles,
//! update reports.

/// Parameters of [`Isam2`] (defaults as GTSAM's `ISAM2Params`).
#[derive(Clone, Debug, PartialEq)]
pub struct Isam2Params {
    /// β: a variable is relinearised when `‖Δ_j‖∞` exceeds this.
    pub relinearize_threshold: f64,
    /// Check for relinearisation every this many updates (≥ 1).
    pub relinearize_skip: usize,
    /// α: back-substitution stops descending where Δ changed by no more than this.
    pub wildfire_threshold: f64,
    /// How the re-eliminated top is ordered (the variables of new factors always go last).
    pub ordering: TopOrdering,
}

/// Elimination ordering of the re-eliminated top of the Bayes tree.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TopOrdering {
    /// Approximate minimum degree (general graphs).
    #[default]
    Amd,
    /// Insertion order of the variables. For time series whose factors span a bounded window
    /// (tracking), this keeps old variables out of the top: AMD, blind to time, may place an
    /// old variable above recent ones, and then every later update re-eliminates it.
    Insertion,
}

impl Default for Isam2Params {
    fn default() -> Self {
        Self {
            relinearize_threshold: 0.1,
            relinearize_skip: 10,
            wildfire_threshold: 0.001,
            ordering: TopOrdering::Amd,
        }
    }
}

/// Handle of a factor inside an [`Isam2`], for removing it later.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct FactorId(pub usize);

/// What one update did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct UpdateReport {
    /// Ids of the new factors, in the order given.
    pub factor_ids: Vec<FactorId>,
    /// Variables relinearised in this update.
    pub relinearized_variables: usize,
    /// Variables re-eliminated (the size of the removed top).
    pub reeliminated_variables: usize,
    /// Cliques created by the re-elimination.
    pub reeliminated_cliques: usize,
    /// Cliques whose Δ was recomputed in back-substitution.
    pub solved_cliques: usize,
    /// Variables held back because nothing constrains them yet.
    pub held_back_variables: usize,
    /// Cliques in the tree after the update.
    pub cliques: usize,
}
