//! Eigenvalue features of a segment (SegMap's seven plus "pointing up").

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use serde::Serialize;

/// Shape features from the eigen-decomposition of a segment's 3×3 covariance.
///
/// The eigenvalues are sorted **descending**, λ₁ ≥ λ₂ ≥ λ₃ ≥ 0, and normalised by their
/// sum (as SegMap does), so that linearity = (λ₁−λ₂)/λ₁ is large for a pole,
/// planarity = (λ₂−λ₃)/λ₁ for a wall and scattering = λ₃/λ₁ for a bush. Sorting them
/// ascending (nalgebra returns them unsorted) would swap those meanings.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct EigenFeatures {
    /// (λ₁−λ₂)/λ₁.
    pub linearity: f32,
    /// (λ₂−λ₃)/λ₁.
    pub planarity: f32,
    /// λ₃/λ₁.
    pub scattering: f32,
    /// ∛(λ₁λ₂λ₃).
    pub omnivariance: f32,
    /// (λ₁−λ₃)/λ₁.
    pub anisotropy: f32,
    /// −Σ λᵢ ln λᵢ.
    pub eigenentropy: f32,
    /// λ₃/(λ₁+λ₂+λ₃) (= λ₃ after normalisation).
    pub change_of_curvature: f32,
    /// |z| of the principal (largest-eigenvalue) axis: 1 for a vertical pole or trunk,
    /// 0 for a horizontal rail.
    pub pointing_up: f32,
    /// The normalised eigenvalues λ₁ ≥ λ₂ ≥ λ₃.
    pub eigenvalues: [f32; 3],
}

impl EigenFeatures {
    /// Features of the covariance `cov` (symmetric, metres²). A degenerate covariance
    /// (all eigenvalues zero, e.g. one point) gives all-zero features.
    pub fn from_covariance(cov: &Matrix3<f64>) -> Self {
        let eig = SymmetricEigen::new(*cov);
        let mut idx = [0usize, 1, 2];
        let ev = eig.eigenvalues;
        // Descending order of eigenvalues.
        idx.sort_by(|&a, &b| ev[b].total_cmp(&ev[a]));
        let l = [
            ev[idx[0]].max(0.0),
            ev[idx[1]].max(0.0),
            ev[idx[2]].max(0.0),
        ];
        let sum = l[0] + l[1] + l[2];
        if sum.partial_cmp(&1e-15) != Some(std::cmp::Ordering::Greater) || !sum.is_finite() {
            return Self::default();
        }
        let e = [l[0] / sum, l[1] / sum, l[2] / sum];
        let principal: Vector3<f64> = eig.eigenvectors.column(idx[0]).into_owned();
        let entropy: f64 = e.iter().filter(|&&v| v > 0.0).map(|&v| -v * v.ln()).sum();
        let e1 = e[0];
        Self {
            linearity: ((e[0] - e[1]) / e1) as f32,
            planarity: ((e[1] - e[2]) / e1) as f32,
            scattering: (e[2] / e1) as f32,
            omnivariance: (e[0] * e[1] * e[2]).cbrt() as f32,
            anisotropy: ((e[0] - e[2]) / e1) as f32,
            eigenentropy: entropy as f32,
            change_of_curvature: e[2] as f32,
            pointing_up: principal.z.abs() as f32,
            eigenvalues: [e[0] as f32, e[1] as f32, e[2] as f32],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pole_wall_and_blob() {
        // A vertical pole: variance along z only.
        let pole = EigenFeatures::from_covariance(&Matrix3::from_diagonal(&Vector3::new(
            0.001, 0.001, 1.0,
        )));
        assert!(pole.linearity > 0.99, "{pole:?}");
        assert!(pole.pointing_up > 0.999);
        // A wall in the x–z plane.
        let wall = EigenFeatures::from_covariance(&Matrix3::from_diagonal(&Vector3::new(
            1.0, 0.0001, 1.0,
        )));
        assert!(wall.planarity > 0.99, "{wall:?}");
        assert!(wall.linearity < 0.01);
        // Isotropic: scattering 1, entropy ln 3.
        let blob = EigenFeatures::from_covariance(&Matrix3::identity());
        assert!((blob.scattering - 1.0).abs() < 1e-6);
        assert!((blob.eigenentropy - 3f32.ln()).abs() < 1e-5);
        assert!((blob.omnivariance - 1.0 / 3.0).abs() < 1e-6);
        assert!((blob.change_of_curvature - 1.0 / 3.0).abs() < 1e-6);
        let zero = EigenFeatures::from_covariance(&Matrix3::zeros());
        assert_eq!(zero, EigenFeatures::default());
    }
}
