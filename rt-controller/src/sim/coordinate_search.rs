//! A bounded coordinate search for a few parameters: [`minimise`] finds a low point of a cost
//! over a [`Problem`]'s box without derivatives.
//!
//! A sweep takes each parameter in turn, the others held: it scans the parameter's whole range
//! on [`GRID_POINTS`] points, then narrows around the best of them by golden-section search
//! until the bracket is narrower than the parameter's tolerance. Sweeps repeat until one moves
//! no parameter by more than its tolerance, or the evaluation budget is spent. The grid makes
//! it robust to the small steps and shallow local minima of a simulated cost (a peak frame that
//! moves, a clipped sample), which defeat finite differences; it suits costs whose parameters
//! act mostly on separate terms.

/// Points of the scan over each parameter's range.
pub const GRID_POINTS: usize = 9;
/// Most sweeps over the parameters.
pub const MAX_SWEEPS: usize = 4;
/// The golden section's inner ratio, `(√5 − 1) / 2`.
const GOLDEN: f64 = 0.618_033_988_749_895;

/// What to minimise over.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Problem<const N: usize> {
    /// Where the search starts (clamped into the box).
    pub start: [f64; N],
    /// Lower corner of the box.
    pub lower: [f64; N],
    /// Upper corner of the box.
    pub upper: [f64; N],
    /// How precisely each parameter is wanted.
    pub tolerance: [f64; N],
    /// Most cost evaluations the search may spend.
    pub max_evaluations: usize,
}

/// Where the search ended.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution<const N: usize> {
    /// The best point found.
    pub x: [f64; N],
    /// The cost there.
    pub cost: f64,
    /// The cost at the start.
    pub start_cost: f64,
    /// Sweeps run.
    pub sweeps: usize,
    /// Cost evaluations spent.
    pub evaluations: usize,
}

/// The search's state: the best point, its cost and the budget spent.
struct Search<'a, const N: usize, E> {
    problem: &'a Problem<N>,
    cost: &'a mut dyn FnMut(&[f64; N]) -> Result<f64, E>,
    best: [f64; N],
    best_cost: f64,
    evaluations: usize,
}

impl<const N: usize, E> Search<'_, N, E> {
    fn spent(&self) -> bool {
        self.evaluations >= self.problem.max_evaluations
    }

    /// The cost with parameter `k` at `value`, the others at the best point; keeps the best.
    fn at(&mut self, k: usize, value: f64) -> Result<f64, E> {
        let mut x = self.best;
        if let Some(v) = x.get_mut(k) {
            *v = value;
        }
        let c = (self.cost)(&x)?;
        self.evaluations += 1;
        if c < self.best_cost {
            self.best = x;
            self.best_cost = c;
        }
        Ok(c)
    }

    /// Scans parameter `k`, then narrows around the best grid point.
    fn line(&mut self, k: usize) -> Result<(), E> {
        let p = self.problem;
        let (Some(&lo), Some(&hi), Some(&tol)) =
            (p.lower.get(k), p.upper.get(k), p.tolerance.get(k))
        else {
            return Ok(());
        };
        let spacing = (hi - lo) / (GRID_POINTS - 1) as f64;
        for i in 0..GRID_POINTS {
            if self.spent() {
                return Ok(());
            }
            self.at(k, lo + spacing * i as f64)?;
        }
        if self.evaluations + 2 > p.max_evaluations {
            return Ok(());
        }
        let centre = self.best.get(k).copied().unwrap_or(lo);
        let (mut a, mut b) = ((centre - spacing).max(lo), (centre + spacing).min(hi));
        let mut c = b - GOLDEN * (b - a);
        let mut d = a + GOLDEN * (b - a);
        let (mut fc, mut fd) = (self.at(k, c)?, self.at(k, d)?);
        while b - a > tol && !self.spent() {
            if fc <= fd {
                (b, d, fd) = (d, c, fc);
                c = b - GOLDEN * (b - a);
                fc = self.at(k, c)?;
            } else {
                (a, c, fc) = (c, d, fd);
                d = a + GOLDEN * (b - a);
                fd = self.at(k, d)?;
            }
        }
        Ok(())
    }
}

/// Minimises `cost` over `problem`'s box; an error from `cost` ends the search.
pub fn minimise<const N: usize, E>(
    problem: &Problem<N>,
    cost: &mut dyn FnMut(&[f64; N]) -> Result<f64, E>,
) -> Result<Solution<N>, E> {
    let mut start = problem.start;
    for ((v, lo), hi) in start.iter_mut().zip(problem.lower).zip(problem.upper) {
        *v = v.clamp(lo, hi);
    }
    let start_cost = cost(&start)?;
    let mut search = Search {
        problem,
        cost,
        best: start,
        best_cost: start_cost,
        evaluations: 1,
    };
    let mut sweeps = 0;
    while sweeps < MAX_SWEEPS && !search.spent() {
        sweeps += 1;
        let before = search.best;
        for k in 0..N {
            search.line(k)?;
        }
        let settled = search
            .best
            .iter()
            .zip(before)
            .zip(problem.tolerance)
            .all(|((now, was), tol)| (now - was).abs() <= tol);
        if settled {
            break;
        }
    }
    Ok(Solution {
        x: search.best,
        cost: search.best_cost,
        start_cost,
        sweeps,
        evaluations: search.evaluations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problem(max_evaluations: usize) -> Problem<3> {
        Problem {
            start: [0.0; 3],
            lower: [-4.0, -4.0, -4.0],
            upper: [4.0, 4.0, 4.0],
            tolerance: [1e-3; 3],
            max_evaluations,
        }
    }

    #[test]
    fn a_coupled_quadratic_is_minimised_within_tolerance() {
        let truth = [1.5, -2.25, 0.5];
        let sut = minimise::<3, ()>(&problem(1000), &mut |x| {
            let [a, b, c] = *x;
            let [ta, tb, tc] = truth;
            Ok((a - ta).powi(2) + (b - tb + 0.2 * (a - ta)).powi(2) + 3.0 * (c - tc).powi(2))
        })
        .unwrap();
        for (got, want) in sut.x.iter().zip(truth) {
            assert!((got - want).abs() < 5e-3, "{sut:?}");
        }
        assert!(sut.cost < sut.start_cost);
    }

    #[test]
    fn a_step_and_a_shallow_dip_do_not_trap_it() {
        let sut = minimise::<3, ()>(&problem(1000), &mut |x| {
            let [a, b, c] = *x;
            let dip = if (a + 3.0).abs() < 0.3 { -0.5 } else { 0.0 };
            Ok((a - 2.0).powi(2) + dip + (b * 4.0).floor().abs() * 0.01 + c * c)
        })
        .unwrap();
        assert!((sut.x[0] - 2.0).abs() < 5e-3, "{sut:?}");
    }

    #[test]
    fn the_search_stays_in_its_box_and_its_budget() {
        let mut calls = 0;
        let sut = minimise::<3, ()>(&problem(40), &mut |x| {
            calls += 1;
            Ok(x.iter().map(|v| (v - 9.0).powi(2)).sum())
        })
        .unwrap();
        assert!(sut.x.iter().all(|v| (-4.0..=4.0).contains(v)), "{sut:?}");
        assert!(sut.evaluations <= 40 + 1 && calls == sut.evaluations);
    }

    #[test]
    fn an_evaluation_error_ends_the_search() {
        let mut calls = 0;
        let sut = minimise::<3, _>(&problem(100), &mut |_| {
            calls += 1;
            if calls > 2 {
                Err("simulation failed")
            } else {
                Ok(1.0)
            }
        });
        assert_eq!(sut, Err("simulation failed"));
    }
}
