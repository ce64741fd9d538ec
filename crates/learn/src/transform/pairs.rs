//! A training or validation pair: the features of images i and j, their class and the true
//! relative pose.

use touchtrack_data::ContactClass;

/// A training / validation example: features of i and j, class, target `T_ij`.
#[derive(Clone, Debug)]
pub struct PairExample {
    /// Features of image i.
    pub fi: Vec<f64>,
    /// Features of image j.
    pub fj: Vec<f64>,
    /// Contact class (of image i).
    pub class: ContactClass,
    /// `[tx, ty, cos θ, sin θ]` of `T_ij`.
    pub target: [f32; 4],
    /// Index of the pair's later image (the image the pairs of one tracker step share).
    pub shared_image: usize,
    /// Which contact episode the pair lies in.
    pub episode: usize,
}

impl PairExample {
    /// The reversed pair (j, i) with target `T_ji = T_ij⁻¹`.
    pub fn reversed(&self) -> PairExample {
        let [tx, ty, c, s] = self.target;
        // T⁻¹ = (−Rᵀt, −θ).
        let (ix, iy) = (-(c * tx + s * ty), -(-s * tx + c * ty));
        PairExample {
            fi: self.fj.clone(),
            fj: self.fi.clone(),
            class: self.class,
            target: [ix, iy, c, -s],
            shared_image: self.shared_image,
            episode: self.episode,
        }
    }
}
