//! librosa's `sequence.dtw` on two 1-D sequences, with scratch sized once.
//!
//! [`Dtw`] holds the accumulated-cost and step matrices for sequences up to a maximum length;
//! [`Dtw::align`] returns a [`DtwAlignment`] (end cost, path length and the adopted normalised
//! distance `D_end / path_len`) and leaves the warping path readable through [`Dtw::path`].
//!
//! Rules reproduced exactly: cost `|a[i] - b[j]|` in `f64`; cells filled row-major; candidate
//! steps tried in the order diagonal (1,1), then (0,1) (same `i`, `j - 1`), then (1,0)
//! (`i - 1`, same `j`), each as `D_prev + cost`, and a later candidate wins only if strictly
//! smaller; backtracking from `(n-1, m-1)` to `(0, 0)`.

use super::FeatureError;

/// Step moves `(di, dj)` in librosa's default order.
const STEPS: [(usize, usize); 3] = [(1, 1), (0, 1), (1, 0)];

/// Most cells [`Dtw::checked_new`] allocates: 16 Mi cells of 9 bytes (151 MB), two sequences
/// of 4096 onset frames (46 s of audio at 44.1 kHz) each.
pub const DTW_MAX_CELLS: usize = 1 << 24;

/// Result of one DTW alignment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DtwAlignment {
    /// Accumulated cost at the end cell, `D[n-1, m-1]` (envelope units, summed over the path).
    pub cost_end: f64,
    /// Number of cells on the warping path, between `max(n, m)` and `n + m - 1`.
    pub path_len: usize,
    /// `cost_end / path_len`: the mean absolute difference per aligned pair.
    pub dtw_norm: f64,
}

/// DTW with preallocated matrices for sequences of up to `max_n` x `max_m` values.
#[derive(Debug, Clone)]
pub struct Dtw {
    max_n: usize,
    max_m: usize,
    acc: Vec<f64>,
    steps: Vec<u8>,
    path: Vec<(usize, usize)>,
}

impl Dtw {
    /// Allocates scratch for sequences of up to `max_n` and `max_m` values.
    pub fn new(max_n: usize, max_m: usize) -> Self {
        Self {
            max_n,
            max_m,
            acc: vec![0.0; max_n * max_m],
            steps: vec![0; max_n * max_m],
            path: Vec::with_capacity((max_n + max_m).saturating_sub(1)),
        }
    }

    /// [`Self::new`], refused when `max_n * max_m` exceeds [`DTW_MAX_CELLS`]: for sequences
    /// whose length comes from the user, not from the episode.
    pub fn checked_new(max_n: usize, max_m: usize) -> Result<Self, FeatureError> {
        let cells = max_n as u128 * max_m as u128;
        if cells > DTW_MAX_CELLS as u128 {
            return Err(FeatureError::DtwTooLarge {
                n: max_n,
                m: max_m,
                cells,
                mib: cells * 9 / (1 << 20),
                max_cells: DTW_MAX_CELLS,
            });
        }
        Ok(Self::new(max_n, max_m))
    }

    /// Aligns `a` (rows) with `b` (columns). Allocates nothing.
    pub fn align(&mut self, a: &[f64], b: &[f64]) -> Result<DtwAlignment, FeatureError> {
        let (n, m) = (a.len(), b.len());
        if n == 0 || m == 0 {
            return Err(FeatureError::EmptySequence { n, m });
        }
        if n > self.max_n || m > self.max_m {
            return Err(FeatureError::SequenceTooLong {
                n,
                m,
                max_n: self.max_n,
                max_m: self.max_m,
            });
        }
        if !a.iter().chain(b).all(|v| v.is_finite()) {
            return Err(FeatureError::NonFiniteSequence);
        }
        self.accumulate(a, b);
        self.backtrack(n, m);
        let cost_end = self.acc[n * m - 1];
        let path_len = self.path.len();
        Ok(DtwAlignment {
            cost_end,
            path_len,
            dtw_norm: cost_end / path_len as f64,
        })
    }

    /// The warping path of the last alignment, ordered from the end cell to `(0, 0)` as
    /// librosa's `wp`.
    pub fn path(&self) -> &[(usize, usize)] {
        &self.path
    }

    fn accumulate(&mut self, a: &[f64], b: &[f64]) {
        let m = b.len();
        let acc = &mut self.acc[..a.len() * m];
        let steps = &mut self.steps[..a.len() * m];
        // Row 0: only (0,1) steps after the start cell.
        let mut run = 0.0;
        for (j, ((d, step), &bj)) in acc.iter_mut().zip(steps.iter_mut()).zip(b).enumerate() {
            run = if j == 0 { 0.0 } else { run } + (a[0] - bj).abs();
            *d = run;
            *step = if j == 0 { 0 } else { 1 };
        }
        for (i, &ai) in a.iter().enumerate().skip(1) {
            let (done, rest) = acc.split_at_mut(i * m);
            let prev = &done[(i - 1) * m..];
            let cur = &mut rest[..m];
            let cur_steps = &mut steps[i * m..(i + 1) * m];
            // Column 0: only a (1,0) step.
            cur[0] = prev[0] + (ai - b[0]).abs();
            cur_steps[0] = 2;
            for j in 1..m {
                let cost = (ai - b[j]).abs();
                let mut best = prev[j - 1] + cost;
                let mut best_step = 0;
                let same_row = cur[j - 1] + cost;
                if same_row < best {
                    best = same_row;
                    best_step = 1;
                }
                let same_column = prev[j] + cost;
                if same_column < best {
                    best = same_column;
                    best_step = 2;
                }
                cur[j] = best;
                cur_steps[j] = best_step;
            }
        }
    }

    fn backtrack(&mut self, n: usize, m: usize) {
        self.path.clear();
        let (mut i, mut j) = (n - 1, m - 1);
        self.path.push((i, j));
        while i > 0 || j > 0 {
            let (di, dj) = STEPS[usize::from(self.steps[i * m + j])];
            i -= di;
            j -= dj;
            self.path.push((i, j));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identical_sequences_align_on_the_diagonal_at_zero_cost() {
        let mut sut = Dtw::new(8, 8);
        let a = [0.0, 1.0, 2.0, 1.0];
        let got = sut.align(&a, &a).unwrap();
        assert_eq!(
            got,
            DtwAlignment {
                cost_end: 0.0,
                path_len: 4,
                dtw_norm: 0.0
            }
        );
        assert_eq!(sut.path(), &[(3, 3), (2, 2), (1, 1), (0, 0)]);
    }

    #[test]
    fn three_way_tie_goes_to_the_diagonal() {
        // C = [[1, 0], [0, 1]]: D = [[1, 1], [1, 2]], and all three candidates of (1,1) are 2.
        let mut sut = Dtw::new(2, 2);
        let got = sut.align(&[0.0, 1.0], &[1.0, 0.0]).unwrap();
        assert_eq!(got.cost_end, 2.0);
        assert_eq!(sut.path(), &[(1, 1), (0, 0)]);
    }

    #[test]
    fn tie_between_side_steps_goes_to_same_row() {
        // a = [3, 0, 2], b = [1, 2, 0]; C = [[2,1,3],[1,2,0],[1,0,2]],
        // D = [[2,3,6],[3,4,3],[4,3,5]]. At (2,2) the diagonal gives 4 + 2, while (2,1) and
        // (1,2) both give 3 + 2: the tie goes to (0,1), i.e. (2,1).
        let mut sut = Dtw::new(3, 3);
        let got = sut.align(&[3.0, 0.0, 2.0], &[1.0, 2.0, 0.0]).unwrap();
        assert_eq!(got.cost_end, 5.0);
        assert_eq!(sut.path(), &[(2, 2), (2, 1), (1, 0), (0, 0)]);
        assert_eq!(got.path_len, 4);
        assert_eq!(got.dtw_norm, 1.25);
    }

    #[test]
    fn unequal_lengths_walk_the_first_row_and_column() {
        let mut sut = Dtw::new(4, 4);
        let got = sut.align(&[1.0], &[1.0, 2.0, 4.0]).unwrap();
        assert_eq!(got.cost_end, 4.0);
        assert_eq!(sut.path(), &[(0, 2), (0, 1), (0, 0)]);
        let got = sut.align(&[0.0, 5.0], &[0.0]).unwrap();
        assert_eq!((got.cost_end, got.path_len), (5.0, 2));
        assert_eq!(sut.path(), &[(1, 0), (0, 0)]);
    }

    #[test]
    fn bad_inputs_are_errors() {
        let mut sut = Dtw::new(2, 2);
        assert_eq!(
            sut.align(&[], &[1.0]),
            Err(FeatureError::EmptySequence { n: 0, m: 1 })
        );
        assert_eq!(
            sut.align(&[1.0; 3], &[1.0]),
            Err(FeatureError::SequenceTooLong {
                n: 3,
                m: 1,
                max_n: 2,
                max_m: 2
            })
        );
        assert_eq!(
            sut.align(&[f64::NAN], &[1.0]),
            Err(FeatureError::NonFiniteSequence)
        );
    }
}
