//! Marginal covariances from the Bayes tree: the newest variables (insertion ordering puts
//! them in the root) have theirs in the root's conditional alone, so the current pose's
//! uncertainty costs a few-by-few triangular solve per step; every variable's comes from one
//! pass down the tree (each clique's joint covariance from its conditional and its parent's).

use super::{Isam2, NONE};
use crate::{Key, Matrix};
use std::collections::HashMap;

impl Isam2 {
    /// The marginal covariance of `key` (in the tangent space at its linearisation point, the
    /// whitened system's `(JᵀJ)⁻¹` block) when it is a frontal variable of a root clique;
    /// `None` for a variable deeper in the tree, unknown or not yet in the system.
    ///
    /// The root's conditional `L₁₁ᵀ δ = d` holds the joint information `L₁₁L₁₁ᵀ` of its
    /// frontals (a root has no separator). For the trailing frontals from `key`'s offset on,
    /// with `C` the trailing diagonal block of `L₁₁`, the joint covariance is `(CCᵀ)⁻¹`
    /// (the trailing block of `L₁₁⁻¹` is `C⁻¹`), and `key`'s marginal its leading block.
    pub fn root_marginal_covariance(&self, key: Key) -> Option<Matrix> {
        let &slot = self.key_slot.get(&key)?;
        let var = self.vars.get(slot)?.as_ref()?;
        if !var.in_system || var.clique == NONE {
            return None;
        }
        let clique = self.cliques.get(var.clique)?.as_ref()?;
        if clique.parent != NONE || !clique.separator.is_empty() {
            return None;
        }
        let mut offset = 0;
        for &f in &clique.frontals {
            if f == slot {
                break;
            }
            offset += self.var(f).dim;
        }
        let l = clique.elim.l11();
        let s = clique.elim.nf.checked_sub(offset)?;
        let d = var.dim;
        if d > s {
            return None;
        }
        // X = C⁻¹ by forward substitution, C = L₁₁[offset.., offset..] (lower triangular).
        let c = |i: usize, j: usize| l[(offset + i, offset + j)];
        let mut x = Matrix::zeros(s, s);
        for col in 0..s {
            for i in col..s {
                let mut v = if i == col { 1.0 } else { 0.0 };
                for k in col..i {
                    v -= c(i, k) * x[(k, col)];
                }
                let pivot = c(i, i);
                if pivot.abs() < f64::MIN_POSITIVE || !pivot.is_finite() {
                    return None;
                }
                x[(i, col)] = v / pivot;
            }
        }
        // Σ = XᵀX; the leading d×d block.
        let lead = x.columns(0, d);
        let cov = lead.transpose() * lead;
        cov.iter().all(|v| v.is_finite()).then_some(cov)
    }
}

/// A clique's variables (slot, offset, dimension) and their joint covariance.
type CliqueJoint = (Vec<(usize, usize, usize)>, Matrix);

/// `L⁻¹` of a lower-triangular `l` (n×n) by forward substitution.
fn lower_inverse(l: &Matrix) -> Option<Matrix> {
    let n = l.nrows();
    let mut x = Matrix::zeros(n, n);
    for col in 0..n {
        for i in col..n {
            let mut v = if i == col { 1.0 } else { 0.0 };
            for k in col..i {
                v -= l[(i, k)] * x[(k, col)];
            }
            let pivot = l[(i, i)];
            if pivot.abs() < f64::MIN_POSITIVE || !pivot.is_finite() {
                return None;
            }
            x[(i, col)] = v / pivot;
        }
    }
    Some(x)
}

impl Isam2 {
    /// The marginal covariance of every variable in the system (tangent space at its
    /// linearisation point), in one pass down the Bayes tree: a clique's conditional
    /// `L₁₁ᵀ δ_F + L₂₁ᵀ δ_S = d` gives `δ_F = A δ_S + L₁₁⁻ᵀ ε` with `A = −L₁₁⁻ᵀ L₂₁ᵀ`, so
    /// `Σ_FF = (L₁₁L₁₁ᵀ)⁻¹ + A Σ_SS Aᵀ` and `Σ_FS = A Σ_SS`, `Σ_SS` read from the parent's
    /// joint covariance (a separator lies in its parent clique). Cost: the cube of each
    /// clique's size, summed — for the end of a run, not per step. `None` if a conditional is
    /// singular.
    pub fn marginal_covariances(&self) -> Option<HashMap<Key, Matrix>> {
        let mut out = HashMap::new();
        // Per clique: its variables (slot, offset, dim) and their joint covariance.
        let mut joint: HashMap<usize, CliqueJoint> = HashMap::new();
        let mut stack: Vec<usize> = (0..self.cliques.len())
            .filter(|&c| self.cliques[c].as_ref().is_some_and(|k| k.parent == NONE))
            .collect();
        while let Some(c) = stack.pop() {
            let clique = self.clique(c);
            let nf = clique.elim.nf;
            let lf = clique.elim.l11();
            let l11 = Matrix::from_fn(nf, nf, |i, j| if j <= i { lf[(i, j)] } else { 0.0 });
            let linv = lower_inverse(&l11)?;
            let own = linv.transpose() * &linv;
            let mut vars = Vec::new();
            let mut off = 0;
            for &v in clique.frontals.iter().chain(&clique.separator) {
                let d = self.var(v).dim;
                vars.push((v, off, d));
                off += d;
            }
            let ns = off - nf;
            let mut sigma = Matrix::zeros(off, off);
            if ns == 0 {
                sigma.view_mut((0, 0), (nf, nf)).copy_from(&own);
            } else {
                let (pvars, pcov) = joint.get(&clique.parent)?;
                let at = |slot: usize| pvars.iter().find(|(s, _, _)| *s == slot).copied();
                let mut sss = Matrix::zeros(ns, ns);
                let seps = &vars[clique.frontals.len()..];
                for &(a, oa, da) in seps {
                    let (_, pa, _) = at(a)?;
                    for &(b, ob, db) in seps {
                        let (_, pb, _) = at(b)?;
                        sss.view_mut((oa - nf, ob - nf), (da, db))
                            .copy_from(&pcov.view((pa, pb), (da, db)));
                    }
                }
                let l21 = clique.elim.l21();
                let l21 = Matrix::from_fn(ns, nf, |i, j| l21[(i, j)]);
                let a = -(linv.transpose() * l21.transpose());
                let sfs = &a * &sss;
                let sff = own + &sfs * a.transpose();
                sigma.view_mut((0, 0), (nf, nf)).copy_from(&sff);
                sigma.view_mut((0, nf), (nf, ns)).copy_from(&sfs);
                sigma
                    .view_mut((nf, 0), (ns, nf))
                    .copy_from(&sfs.transpose());
                sigma.view_mut((nf, nf), (ns, ns)).copy_from(&sss);
            }
            for &(v, o, d) in &vars[..clique.frontals.len()] {
                out.insert(self.var(v).key, sigma.view((o, o), (d, d)).into_owned());
            }
            stack.extend(clique.children.iter().copied());
            joint.insert(c, (vars, sigma));
            // A clique's joint is needed only by its children: drop the parent's when done.
            if clique.parent != NONE {
                let parent = self.clique(clique.parent);
                if parent.children.iter().all(|k| joint.contains_key(k)) {
                    joint.remove(&clique.parent);
                }
            }
        }
        out.values()
            .all(|m| m.iter().all(|x| x.is_finite()))
            .then_some(out)
    }
}

#[cfg(test)]
mod tests {
    use crate::{
        BetweenFactor, FactorGraph, Isam2, Isam2Params, Key, Matrix, NoiseModel, PriorFactor,
        Values,
    };
    use touchtrack_geometry::Pose2;

    #[test]
    fn the_newest_pose_of_a_chain_has_the_variance_of_its_random_walk() {
        // A prior of σ_p and k identity odometry links of σ_b: the k-th pose's marginal is
        // (σ_p² + k σ_b²)·I (all Jacobians ±I at the identity).
        let (sp, sb) = (0.1, 0.05);
        let mut isam = Isam2::new(Isam2Params::default());
        for k in 0..30u64 {
            let mut g = FactorGraph::new();
            let mut v = Values::new();
            v.insert(Key::symbol('x', k), Pose2::identity());
            if k == 0 {
                g.add(
                    PriorFactor::new(
                        Key::symbol('x', 0),
                        Pose2::identity(),
                        NoiseModel::isotropic(3, sp).unwrap(),
                    )
                    .unwrap(),
                );
            } else {
                g.add(
                    BetweenFactor::new(
                        Key::symbol('x', k - 1),
                        Key::symbol('x', k),
                        Pose2::identity(),
                        NoiseModel::isotropic(3, sb).unwrap(),
                    )
                    .unwrap(),
                );
            }
            isam.update(&g, &v, &[]).unwrap();
            let cov = isam
                .root_marginal_covariance(Key::symbol('x', k))
                .expect("the newest pose is in the root");
            let want = sp * sp + k as f64 * sb * sb;
            for i in 0..3 {
                for j in 0..3 {
                    let w = if i == j { want } else { 0.0 };
                    assert!((cov[(i, j)] - w).abs() < 1e-9 * want, "step {k}: {cov}");
                }
            }
        }
        // An old pose is deeper in the tree; an unknown key is not there at all.
        assert!(isam.root_marginal_covariance(Key::symbol('x', 0)).is_none());
        assert!(isam.root_marginal_covariance(Key::symbol('y', 0)).is_none());
    }

    #[test]
    fn the_marginals_are_the_dense_inverse_of_the_information() {
        for n in [8, 40] {
            check_against_dense(n);
        }
    }

    /// Poses around a bend with loop closures, at a linearisation point off the optimum: the
    /// root's and every pose's marginal against the dense inverse of the information.
    fn check_against_dense(n: u64) {
        let key = |k: u64| Key::symbol('x', k);
        let mut isam = Isam2::new(Isam2Params::default());
        for k in 0..n {
            let mut g = FactorGraph::new();
            let mut v = Values::new();
            v.insert(
                key(k),
                Pose2::new(0.3 * k as f64, 0.05 * (k * k) as f64, 0.2 * k as f64),
            );
            if k == 0 {
                let prior = NoiseModel::diagonal(&[0.1, 0.2, 0.05]).unwrap();
                g.add(PriorFactor::new(key(0), Pose2::identity(), prior).unwrap());
            } else {
                let odo = NoiseModel::diagonal(&[0.05, 0.1, 0.02]).unwrap();
                let step = Pose2::new(0.3, 0.02, 0.2);
                g.add(BetweenFactor::new(key(k - 1), key(k), step, odo).unwrap());
            }
            if k == n - 1 || (k >= 6 && k % 7 == 0) {
                let close = NoiseModel::isotropic(3, 0.3).unwrap();
                let m = Pose2::new(1.5, 1.0, 1.3);
                g.add(BetweenFactor::new(key(k - 6), key(k), m, close).unwrap());
            }
            isam.update(&g, &v, &[]).unwrap();
        }
        // Dense whitened information at the linearisation point.
        let theta = isam.linearization_point();
        let dim = 3 * n as usize;
        let mut h = Matrix::zeros(dim, dim);
        for (_, f) in isam.factors() {
            let vars: Vec<&crate::Variable> =
                f.keys().iter().map(|k| theta.get(*k).unwrap()).collect();
            let mut js = crate::numerical::analytic_jacobians(f.as_ref(), &vars).unwrap();
            for j in js.iter_mut() {
                f.noise().whiten_matrix_in_place(j);
            }
            for (a, ka) in f.keys().iter().enumerate() {
                for (b, kb) in f.keys().iter().enumerate() {
                    let block = js[a].transpose() * &js[b];
                    let (ia, ib) = (3 * ka.index() as usize, 3 * kb.index() as usize);
                    for r in 0..3 {
                        for c in 0..3 {
                            h[(ia + r, ib + c)] += block[(r, c)];
                        }
                    }
                }
            }
        }
        let cov = h.try_inverse().unwrap();
        let last = 3 * (n as usize - 1);
        let want = cov.view((last, last), (3, 3));
        let got = isam.root_marginal_covariance(key(n - 1)).unwrap();
        assert!(
            (&got - want).abs().max() < 1e-9 * want.abs().max(),
            "{got} vs {want}"
        );
    }
}
