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
    /// Take the fast path when an update only extends the root clique: its assembled front is
    /// kept between updates instead of re-assembled from every factor inside it (the same
    /// system; the estimate agrees with the general path's up to rounding when α is 0, within
    /// α's reach otherwise). Off only to compare with the general path.
    pub extend_root: bool,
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
            extend_root: true,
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
    /// Where the update's time went.
    pub profile: UpdateProfile,
}

/// Where one update's wall time went (s), and the dense work of its re-eliminated fronts: the
/// contact-step profile. Timers are a few `Instant::now()` per update and two per front.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateProfile {
    /// Steps 0–1: validation, new variables and factors (their linearisation).
    pub gather: f64,
    /// Steps 2–4: removals, fluid relinearisation, admission of held-back variables.
    pub relinearize: f64,
    /// Steps 5–7, symbolic part: the top, the factors inside it, its ordering, the supernodes.
    pub symbolic: f64,
    /// Step 7, assembly: the dense fronts allocated, the cached factors and the orphaned
    /// subtrees' boundaries scattered in.
    pub assemble: f64,
    /// Step 7, extend-add: the new children's boundaries (Schur complements) added in.
    pub extend_add: f64,
    /// Step 7, the dense kernels: partial Cholesky of every front (the floor's part).
    pub factor: f64,
    /// Steps 8–9: the new cliques installed, back-substitution and the wildfire.
    pub solve: f64,
    /// Step 6 of the update: removals committed and the estimate refreshed.
    pub estimate: f64,
    /// Fronts re-eliminated.
    pub fronts: usize,
    /// Cached linear factors scattered into them.
    pub factors_assembled: usize,
    /// Largest front (frontal + separator dimension).
    pub largest_front: usize,
    /// Frontal dimension of that front (the floor times the kernel at each of the two largest
    /// fronts' own shapes).
    pub largest_front_frontal: usize,
    /// Second largest front, and its frontal dimension (0 when there was one front).
    pub second_front: usize,
    /// See `second_front`.
    pub second_front_frontal: usize,
    /// Floating-point operations of the fronts' partial Cholesky (Cholesky of the frontal
    /// block, the triangular solve for the separator rows, the Schur complement's lower
    /// triangle): `nf³/3 + nf²·ns + nf·ns²`.
    pub front_flops: f64,
    /// The update took the root-extension fast path (no symbolic phase, no re-assembly of the
    /// root's factors).
    pub extended_root: bool,
    /// The fast path reused the root factor's leading band (its block column kept from the
    /// last update, only the rest factored).
    pub band_reused: bool,
}

impl UpdateProfile {
    /// The whole update as the profile saw it (s).
    pub fn total(&self) -> f64 {
        self.gather
            + self.relinearize
            + self.symbolic
            + self.assemble
            + self.extend_add
            + self.factor
            + self.solve
            + self.estimate
    }

    /// Counts one eliminated front of `nf` frontal dimensions out of `dim`, with `factors`
    /// cached factors assembled into it.
    pub(crate) fn count_front(&mut self, nf: usize, dim: usize, factors: usize) {
        self.fronts += 1;
        self.factors_assembled += factors;
        if dim > self.largest_front {
            self.second_front = self.largest_front;
            self.second_front_frontal = self.largest_front_frontal;
            self.largest_front = dim;
            self.largest_front_frontal = nf;
        } else if dim > self.second_front {
            self.second_front = dim;
            self.second_front_frontal = nf;
        }
        self.front_flops += Self::flops_of_front(nf, dim - nf);
    }

    /// Flops of partially eliminating a front of `nf` frontal and `ns` separator dimensions.
    pub fn flops_of_front(nf: usize, ns: usize) -> f64 {
        let (f, s) = (nf as f64, ns as f64);
        f * f * f / 3.0 + f * f * s + f * s * s
    }
}
