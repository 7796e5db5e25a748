//! The factorisation the Goldfarb-Idnani method keeps of its active constraint normals, for an
//! identity Hessian.
//!
//! With `N_A` the `N x q` matrix of the active (normalised) normals, the method keeps an
//! orthogonal `J` and an upper-triangular `R` (`q x q`) with
//!
//! ```text
//!     Jᵀ N_A = [R; 0],   i.e.   N_A = J₁ R   (J₁ = the first q columns of J).
//! ```
//!
//! Goldfarb and Idnani write `J = L⁻ᵀ Q` for a Hessian `G = L Lᵀ`; here `G = I`, so `J` is just
//! the orthogonal factor of a QR factorisation of `N_A`. Adding a normal appends a column and
//! restores the triangle with Givens rotations from the bottom; dropping one deletes a column
//! and restores the triangle with Givens rotations on the rows below it. Both apply the same
//! rotations to the columns of `J`, so the identity above holds after every update in `O(N²)`.

use super::Vector;
use crate::math::Real;
use nalgebra::SMatrix;

/// `J` and `R` of the active normals (see the module documentation).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ActiveFactor<const N: usize> {
    /// Orthogonal; its first `q` columns span the active normals.
    j: SMatrix<Real, N, N>,
    /// Upper triangular in its leading `q x q` block, zero elsewhere.
    r: SMatrix<Real, N, N>,
    /// The number of active normals.
    q: usize,
}

/// The rotation `(c, s)` with `c a + s b = hypot(a, b)` and `-s a + c b = 0`, and that length.
/// A zero vector gives the identity rotation.
fn givens(a: Real, b: Real) -> (Real, Real, Real) {
    let h = (a * a + b * b).sqrt();
    if h == 0.0 {
        (1.0, 0.0, 0.0)
    } else {
        (a / h, b / h, h)
    }
}

impl<const N: usize> ActiveFactor<N> {
    /// The factorisation of an empty active set: `J = I`, `q = 0`.
    pub(crate) fn new() -> Self {
        Self {
            j: SMatrix::identity(),
            r: SMatrix::zeros(),
            q: 0,
        }
    }

    /// Back to the empty active set.
    pub(crate) fn reset(&mut self) {
        self.j = SMatrix::identity();
        self.r = SMatrix::zeros();
        self.q = 0;
    }

    /// The number of active normals `q`.
    pub(crate) fn len(&self) -> usize {
        self.q
    }

    /// `d = Jᵀ n`: the coordinates of a normal in the basis `J`. Its first `q` entries are
    /// `d₁`, the rest `d₂`.
    pub(crate) fn coordinates(&self, n: &Vector<N>) -> Vector<N> {
        self.j.tr_mul(n)
    }

    /// The primal step direction `z = J₂ d₂` (the part of `n` orthogonal to the active
    /// normals) and `|d₂|²`, which equals `z . n`.
    pub(crate) fn primal_direction(&self, d: &Vector<N>) -> (Vector<N>, Real) {
        let mut z = Vector::<N>::zeros();
        let mut d2 = 0.0;
        for i in self.q..N {
            z.axpy(d[i], &self.j.column(i), 1.0);
            d2 += d[i] * d[i];
        }
        (z, d2)
    }

    /// The dual step direction `r = R⁻¹ d₁` (the coefficients of the projection of `n` onto the
    /// active normals), in the first `q` entries of the result; the rest are zero.
    ///
    /// A zero diagonal entry of `R` (never produced by [`ActiveFactor::add`], which only adds
    /// independent normals) gives non-finite entries, which the caller checks.
    pub(crate) fn dual_direction(&self, d: &Vector<N>) -> Vector<N> {
        let mut r = Vector::<N>::zeros();
        for i in (0..self.q).rev() {
            let mut acc = d[i];
            for k in i + 1..self.q {
                acc -= self.r[(i, k)] * r[k];
            }
            r[i] = acc / self.r[(i, i)];
        }
        r
    }

    /// Appends the normal with coordinates `d = Jᵀ n` as active column `q`.
    ///
    /// Rotates `d₂` onto its first entry (and `J`'s columns with it), then stores the first
    /// `q + 1` entries of `d` as the new column of `R`.
    ///
    /// # Returns
    /// `false`, changing nothing, when the active set is already full (`q = N`).
    pub(crate) fn add(&mut self, d: &Vector<N>) -> bool {
        let q = self.q;
        if q >= N {
            return false;
        }
        let mut d = *d;
        for i in (q + 1..N).rev() {
            let (c, s, h) = givens(d[i - 1], d[i]);
            if s == 0.0 {
                continue;
            }
            d[i - 1] = h;
            d[i] = 0.0;
            self.rotate_columns(i - 1, c, s);
        }
        for i in 0..=q {
            self.r[(i, q)] = d[i];
        }
        self.q = q + 1;
        true
    }

    /// Removes active column `k` (`k < q`), shifting the later columns left.
    ///
    /// The shifted block of `R` is upper Hessenberg; rotations of rows `(i, i + 1)` for
    /// `i = k..q-1` make it triangular again, and the same rotations of `J`'s columns keep
    /// `N_A = J₁ R`. An index out of range changes nothing.
    pub(crate) fn remove(&mut self, k: usize) {
        let q = self.q;
        if k >= q {
            return;
        }
        for col in k..q - 1 {
            for i in 0..=col + 1 {
                self.r[(i, col)] = self.r[(i, col + 1)];
            }
        }
        for i in 0..q {
            self.r[(i, q - 1)] = 0.0;
        }
        for i in k..q - 1 {
            let (c, s, h) = givens(self.r[(i, i)], self.r[(i + 1, i)]);
            if s == 0.0 {
                continue;
            }
            self.r[(i, i)] = h;
            self.r[(i + 1, i)] = 0.0;
            for col in i + 1..q - 1 {
                let (top, bottom) = (self.r[(i, col)], self.r[(i + 1, col)]);
                self.r[(i, col)] = c * top + s * bottom;
                self.r[(i + 1, col)] = -s * top + c * bottom;
            }
            self.rotate_columns(i, c, s);
        }
        self.q = q - 1;
    }

    /// `[J_i, J_{i+1}] <- [c J_i + s J_{i+1}, -s J_i + c J_{i+1}]`.
    fn rotate_columns(&mut self, i: usize, c: Real, s: Real) {
        for row in 0..N {
            let (left, right) = (self.j[(row, i)], self.j[(row, i + 1)]);
            self.j[(row, i)] = c * left + s * right;
            self.j[(row, i + 1)] = -s * left + c * right;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    type V4 = Vector<4>;

    /// `J₁ R` rebuilt column by column, to compare with the normals that were added.
    fn rebuild(f: &ActiveFactor<4>) -> Vec<V4> {
        (0..f.q)
            .map(|c| {
                let mut v = V4::zeros();
                for i in 0..=c {
                    v.axpy(f.r[(i, c)], &f.j.column(i), 1.0);
                }
                v
            })
            .collect()
    }

    fn assert_orthogonal(f: &ActiveFactor<4>) {
        let e = f.j.transpose() * f.j - SMatrix::<Real, 4, 4>::identity();
        assert!(e.norm() < 1e-13, "J not orthogonal: {e}");
    }

    #[test]
    fn add_and_remove_keep_the_qr_identity() {
        let normals = [
            V4::new(1.0, 2.0, 0.0, -1.0),
            V4::new(0.5, -1.0, 3.0, 0.0),
            V4::new(0.0, 0.0, 1.0, 1.0),
            V4::new(2.0, 0.1, 0.2, 0.3),
        ];
        let mut f = ActiveFactor::<4>::new();
        for n in &normals {
            let d = f.coordinates(n);
            assert!(f.add(&d));
            assert_orthogonal(&f);
        }
        assert!(
            !f.add(&V4::zeros()),
            "a full active set must refuse a fifth normal"
        );
        let mut expected = normals.to_vec();
        for k in [1, 0, 1, 0] {
            f.remove(k);
            expected.remove(k);
            assert_orthogonal(&f);
            for (got, want) in rebuild(&f).iter().zip(&expected) {
                assert!((got - want).norm() < 1e-13, "{got} != {want}");
            }
            for c in 0..4 {
                for i in 0..4 {
                    if c >= f.q || i > c {
                        assert_eq!(f.r[(i, c)], 0.0, "R[{i}, {c}] outside the triangle");
                    }
                }
            }
        }
        assert_eq!(f.len(), 0);
    }

    #[test]
    fn directions_split_a_normal_into_span_and_complement() {
        let mut f = ActiveFactor::<4>::new();
        let a = V4::new(1.0, 1.0, 0.0, 0.0);
        let b = V4::new(0.0, 1.0, 1.0, 0.0);
        for n in [&a, &b] {
            let d = f.coordinates(n);
            f.add(&d);
        }
        let n = a * 2.0 - b * 3.0 + V4::new(0.0, 0.0, 0.0, 5.0);
        let d = f.coordinates(&n);
        let (z, d2) = f.primal_direction(&d);
        let r = f.dual_direction(&d);
        assert!((z - V4::new(0.0, 0.0, 0.0, 5.0)).norm() < 1e-13);
        assert!((d2 - 25.0).abs() < 1e-12);
        assert!((r[0] - 2.0).abs() < 1e-13 && (r[1] + 3.0).abs() < 1e-13);
        assert_eq!((r[2], r[3]), (0.0, 0.0));
    }
}
