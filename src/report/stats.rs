//! Two-sample statistics for comparing standard and recurrent elites.
//!
//! - [`welch_t_test`]: Welch's unequal-variance t-test (R's `t.test` default, which is
//!   what thesis Table 7.2 reports), with the Welch–Satterthwaite degrees of freedom and
//!   the two-sided p-value from Student's t survival function.
//! - [`mann_whitney_u`]: the Mann–Whitney U (Wilcoxon rank-sum) test with the normal
//!   approximation, tie correction and continuity correction, as R's
//!   `wilcox.test(exact = FALSE, correct = TRUE)` and scipy's
//!   `mannwhitneyu(method = "asymptotic", use_continuity = True)`.
//! - [`paired_t_test`] and [`wilcoxon_signed_rank`]: the paired tests, for two elites
//!   scored on the same episode seeds (R's `t.test(paired = TRUE)` and
//!   `wilcox.test(paired = TRUE)`).
//! - [`percent_difference`] and [`percent_difference_vs_pair_mean`]: the "difference"
//!   column.
//! - [`median`] and [`bootstrap_median_ci`]: the learning-curve summaries of Figure 7.2.
//!
//! Every function is deterministic; the bootstrap takes its seed as an argument.

use rand::RngExt;
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use statrs::distribution::{ContinuousCDF, Normal, StudentsT};

/// Errors of the statistics functions: all are about unusable input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StatsError {
    /// A sample is too small for the statistic.
    #[error("{what} needs at least {need} values per sample, got {got}")]
    TooFew {
        /// The statistic.
        what: &'static str,
        /// The minimum sample size.
        need: usize,
        /// The size given.
        got: usize,
    },
    /// A sample holds NaN or an infinity.
    #[error("{what}: sample contains a non-finite value ({value})")]
    NonFinite {
        /// The statistic.
        what: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A parameter is out of its range.
    #[error("{0}")]
    BadParameter(String),
}

/// The result of Welch's t-test of `a` against `b`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TTest {
    /// `(mean(a) - mean(b)) / sqrt(var(a)/n_a + var(b)/n_b)`; ±inf when both variances
    /// are zero and the means differ, 0 when both samples are the same constant.
    pub t: f64,
    /// Welch–Satterthwaite degrees of freedom (`n_a + n_b - 2` when both variances are 0).
    pub df: f64,
    /// Two-sided p-value.
    pub p_two_sided: f64,
}

/// The result of the Mann–Whitney U test of `a` against `b`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MannWhitney {
    /// U statistic of `a`: the number of pairs with `a_i > b_j`, ties counting one half
    /// (scipy's `statistic`, R's `W`).
    pub u: f64,
    /// The continuity-corrected normal score; 0 when every value is tied.
    pub z: f64,
    /// Two-sided p-value (1 when every value is tied).
    pub p_two_sided: f64,
}

fn check(what: &'static str, need: usize, xs: &[f64]) -> Result<(), StatsError> {
    if xs.len() < need {
        return Err(StatsError::TooFew {
            what,
            need,
            got: xs.len(),
        });
    }
    match xs.iter().find(|x| !x.is_finite()) {
        Some(&value) => Err(StatsError::NonFinite { what, value }),
        None => Ok(()),
    }
}

/// Arithmetic mean; `None` for an empty slice.
pub fn mean(xs: &[f64]) -> Option<f64> {
    if xs.is_empty() {
        None
    } else {
        Some(xs.iter().sum::<f64>() / xs.len() as f64)
    }
}

/// Sample variance with `n - 1` in the denominator; `None` for fewer than 2 values.
pub fn sample_variance(xs: &[f64]) -> Option<f64> {
    if xs.len() < 2 {
        return None;
    }
    let m = mean(xs)?;
    Some(xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (xs.len() as f64 - 1.0))
}

/// Welch's two-sample t-test (two-sided), as `scipy.stats.ttest_ind(a, b,
/// equal_var=False)` and R's `t.test(a, b)`.
///
/// Both samples need at least 2 finite values. Zero variance on both sides is decided
/// without dividing by zero: the same constant gives `t = 0, p = 1`, different constants
/// give `t = ±inf, p = 0`.
pub fn welch_t_test(a: &[f64], b: &[f64]) -> Result<TTest, StatsError> {
    const WHAT: &str = "Welch's t-test";
    check(WHAT, 2, a)?;
    check(WHAT, 2, b)?;
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let (ma, mb) = (mean(a).unwrap_or(0.0), mean(b).unwrap_or(0.0));
    let sa = sample_variance(a).unwrap_or(0.0) / na;
    let sb = sample_variance(b).unwrap_or(0.0) / nb;
    let se2 = sa + sb;
    if se2 == 0.0 {
        let df = na + nb - 2.0;
        return Ok(if ma == mb {
            TTest {
                t: 0.0,
                df,
                p_two_sided: 1.0,
            }
        } else {
            TTest {
                t: if ma > mb {
                    f64::INFINITY
                } else {
                    f64::NEG_INFINITY
                },
                df,
                p_two_sided: 0.0,
            }
        });
    }
    let t = (ma - mb) / se2.sqrt();
    let df = se2 * se2 / (sa * sa / (na - 1.0) + sb * sb / (nb - 1.0));
    let dist = StudentsT::new(0.0, 1.0, df)
        .map_err(|e| StatsError::BadParameter(format!("Student's t with df = {df}: {e}")))?;
    let p = (2.0 * dist.sf(t.abs())).min(1.0);
    Ok(TTest {
        t,
        df,
        p_two_sided: p,
    })
}

/// Average ranks (1-based) of `values`, ties sharing the mean of their ranks, and the
/// tie term `sum(t^3 - t)` over groups of tied values.
fn average_ranks(values: &[f64]) -> (Vec<f64>, f64) {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&i, &j| values[i].total_cmp(&values[j]));
    let mut ranks = vec![0.0; values.len()];
    let mut tie_term = 0.0;
    let mut start = 0;
    while start < order.len() {
        let mut end = start + 1;
        while end < order.len() && values[order[end]] == values[order[start]] {
            end += 1;
        }
        // Positions start..end (0-based) hold ranks start+1..=end.
        let rank = (start + 1 + end) as f64 / 2.0;
        for &k in &order[start..end] {
            ranks[k] = rank;
        }
        let t = (end - start) as f64;
        tie_term += t * t * t - t;
        start = end;
    }
    (ranks, tie_term)
}

/// Mann–Whitney U test (two-sided) with the normal approximation, tie correction and
/// continuity correction: R's `wilcox.test(a, b, exact = FALSE, correct = TRUE)`, scipy's
/// `mannwhitneyu(a, b, alternative='two-sided', use_continuity=True,
/// method='asymptotic')`.
///
/// Both samples need at least 1 finite value. When every value is tied the variance is
/// zero and the test says nothing: `z = 0`, `p = 1`.
pub fn mann_whitney_u(a: &[f64], b: &[f64]) -> Result<MannWhitney, StatsError> {
    const WHAT: &str = "Mann-Whitney U test";
    check(WHAT, 1, a)?;
    check(WHAT, 1, b)?;
    let (n1, n2) = (a.len() as f64, b.len() as f64);
    let n = n1 + n2;
    let all: Vec<f64> = a.iter().chain(b).copied().collect();
    let (ranks, tie_term) = average_ranks(&all);
    let r1: f64 = ranks[..a.len()].iter().sum();
    let u = r1 - n1 * (n1 + 1.0) / 2.0;
    let mu = n1 * n2 / 2.0;
    let var = n1 * n2 / 12.0 * ((n + 1.0) - tie_term / (n * (n - 1.0)));
    if var <= 0.0 {
        return Ok(MannWhitney {
            u,
            z: 0.0,
            p_two_sided: 1.0,
        });
    }
    let d = u - mu;
    // R: CORRECTION = sign(z) * 0.5, so no correction when U equals its mean.
    let correction = if d > 0.0 {
        0.5
    } else if d < 0.0 {
        -0.5
    } else {
        0.0
    };
    let z = (d - correction) / var.sqrt();
    let normal = Normal::new(0.0, 1.0)
        .map_err(|e| StatsError::BadParameter(format!("standard normal: {e}")))?;
    let p = (2.0 * normal.sf(z.abs())).min(1.0);
    Ok(MannWhitney {
        u,
        z,
        p_two_sided: p,
    })
}

/// The paired t-test (two-sided) of `a` against `b`, pairs `(a_i, b_i)`: a one-sample t
/// of the differences, `df = n - 1`; as `scipy.stats.ttest_rel(a, b)` and R's
/// `t.test(a, b, paired = TRUE)`. Needs at least 2 pairs. Differences of zero variance
/// are decided without dividing by zero: all zero gives `t = 0, p = 1`, a non-zero
/// constant gives `t = ±inf, p = 0`.
pub fn paired_t_test(a: &[f64], b: &[f64]) -> Result<TTest, StatsError> {
    const WHAT: &str = "the paired t-test";
    let d = differences(WHAT, a, b)?;
    check(WHAT, 2, &d)?;
    let n = d.len() as f64;
    let (m, var) = (mean(&d).unwrap_or(0.0), sample_variance(&d).unwrap_or(0.0));
    let df = n - 1.0;
    if var == 0.0 {
        let t = if m == 0.0 {
            0.0
        } else {
            m.signum() * f64::INFINITY
        };
        let p_two_sided = if m == 0.0 { 1.0 } else { 0.0 };
        return Ok(TTest { t, df, p_two_sided });
    }
    let t = m / (var / n).sqrt();
    let dist = StudentsT::new(0.0, 1.0, df)
        .map_err(|e| StatsError::BadParameter(format!("Student's t with df = {df}: {e}")))?;
    Ok(TTest {
        t,
        df,
        p_two_sided: (2.0 * dist.sf(t.abs())).min(1.0),
    })
}

/// The result of the Wilcoxon signed-rank test of `a` against `b`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SignedRank {
    /// `V`: the sum of the ranks of the positive differences `a_i - b_i` (R's `V`).
    pub v: f64,
    /// Pairs with a non-zero difference (zeros are dropped, as R and scipy's default).
    pub n: usize,
    /// Whether `p` is exact (no ties among |d|, no zeros, n < 50) or the normal
    /// approximation.
    pub exact: bool,
    /// Two-sided p-value (1 when every difference is zero).
    pub p_two_sided: f64,
}

/// The Wilcoxon signed-rank test (two-sided) of pairs `(a_i, b_i)`, R's
/// `wilcox.test(a, b, paired = TRUE)`: zero differences dropped; the exact null
/// distribution of `V` when there are fewer than 50 pairs and no ties or zeros (scipy's
/// `wilcoxon(method = "exact")`), otherwise the normal approximation with the tie and
/// continuity corrections (scipy's `wilcoxon(method = "approx", correction = True)`).
/// Chosen as R does: scipy's `auto` also applies the exact distribution to tied data,
/// where it is not exact.
pub fn wilcoxon_signed_rank(a: &[f64], b: &[f64]) -> Result<SignedRank, StatsError> {
    const WHAT: &str = "the Wilcoxon signed-rank test";
    let d = differences(WHAT, a, b)?;
    check(WHAT, 1, &d)?;
    let had_zeros = d.contains(&0.0);
    let d: Vec<f64> = d.into_iter().filter(|&x| x != 0.0).collect();
    let n = d.len();
    if n == 0 {
        return Ok(SignedRank {
            v: 0.0,
            n,
            exact: false,
            p_two_sided: 1.0,
        });
    }
    let abs: Vec<f64> = d.iter().map(|x| x.abs()).collect();
    let (ranks, tie_term) = average_ranks(&abs);
    let v: f64 = ranks
        .iter()
        .zip(&d)
        .filter(|(_, x)| **x > 0.0)
        .map(|(r, _)| r)
        .sum();
    let nf = n as f64;
    let mu = nf * (nf + 1.0) / 4.0;
    if n < 50 && tie_term == 0.0 && !had_zeros {
        // counts[s]: the subsets of the ranks 1..=n with sum s, all 2^n equally likely.
        let max = n * (n + 1) / 2;
        let mut counts = vec![0.0f64; max + 1];
        counts[0] = 1.0;
        for k in 1..=n {
            for s in (k..=max).rev() {
                counts[s] += counts[s - k];
            }
        }
        let total = 2f64.powi(n as i32);
        // V is an integer here; the tail on V's side of the mean, doubled.
        let vi = v.round() as usize;
        let tail: f64 = if v <= mu {
            counts[..=vi].iter().sum()
        } else {
            counts[vi..].iter().sum()
        };
        return Ok(SignedRank {
            v,
            n,
            exact: true,
            p_two_sided: (2.0 * tail / total).min(1.0),
        });
    }
    let var = nf * (nf + 1.0) * (2.0 * nf + 1.0) / 24.0 - tie_term / 48.0;
    if var <= 0.0 {
        return Ok(SignedRank {
            v,
            n,
            exact: false,
            p_two_sided: 1.0,
        });
    }
    let z = v - mu;
    let correction = 0.5 * z.signum() * f64::from(u8::from(z != 0.0));
    let z = (z - correction) / var.sqrt();
    let normal = Normal::new(0.0, 1.0)
        .map_err(|e| StatsError::BadParameter(format!("standard normal: {e}")))?;
    Ok(SignedRank {
        v,
        n,
        exact: false,
        p_two_sided: (2.0 * normal.sf(z.abs())).min(1.0),
    })
}

/// `a_i - b_i`, refusing samples of different lengths.
fn differences(what: &'static str, a: &[f64], b: &[f64]) -> Result<Vec<f64>, StatsError> {
    if a.len() != b.len() {
        return Err(StatsError::BadParameter(format!(
            "{what} needs pairs: {} values against {}",
            a.len(),
            b.len()
        )));
    }
    Ok(a.iter().zip(b).map(|(x, y)| x - y).collect())
}

/// The number of distinct values of `xs` (bitwise): under the thesis protocol a
/// deterministic elite plays at most 30 distinct episodes, whatever the episode count.
pub fn distinct(xs: &[f64]) -> usize {
    let mut v: Vec<u64> = xs.iter().map(|x| x.to_bits()).collect();
    v.sort_unstable();
    v.dedup();
    v.len()
}

/// The difference of `recurrent_mean` from `standard_mean` in percent of the standard:
/// `(rec - std) / |std| * 100`.
///
/// `0/0` (both means zero) is defined as `0.0`; a non-zero recurrent mean over a zero
/// standard mean gives `±inf` (never NaN).
///
/// Note: the published "difference" column of thesis Table 7.2 is *not* this quantity;
/// it matches [`percent_difference_vs_pair_mean`] (e.g. Asteroids 2120 -> 3690 is +74 %
/// of the standard but the thesis prints +54 %).
pub fn percent_difference(standard_mean: f64, recurrent_mean: f64) -> f64 {
    let d = recurrent_mean - standard_mean;
    if standard_mean == 0.0 {
        if d == 0.0 {
            0.0
        } else {
            d.signum() * f64::INFINITY
        }
    } else {
        d / standard_mean.abs() * 100.0
    }
}

/// The difference in percent of the mean of the two absolute values:
/// `(rec - std) / ((|std| + |rec|) / 2) * 100`, `0/0` defined as `0.0`.
///
/// This reproduces the published "difference" column of thesis Table 7.2 from its
/// published means (Asteroids: 1570 / 2905 = +54 %, Crazy Climber: +21 %, Krull: -13 %).
pub fn percent_difference_vs_pair_mean(standard_mean: f64, recurrent_mean: f64) -> f64 {
    let d = recurrent_mean - standard_mean;
    let base = (standard_mean.abs() + recurrent_mean.abs()) / 2.0;
    if base == 0.0 {
        0.0
    } else {
        d / base * 100.0
    }
}

/// The median (mean of the two middle values for an even count); `None` when empty or
/// when a value is NaN.
pub fn median(xs: &[f64]) -> Option<f64> {
    if xs.is_empty() || xs.iter().any(|x| x.is_nan()) {
        return None;
    }
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    Some(median_sorted(&v))
}

fn median_sorted(v: &[f64]) -> f64 {
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

/// Quantile of sorted data with linear interpolation (R's type 7, numpy's default).
fn quantile_sorted(v: &[f64], q: f64) -> f64 {
    let h = (v.len() - 1) as f64 * q;
    let lo = h.floor() as usize;
    let hi = h.ceil() as usize;
    v[lo] + (h - lo as f64) * (v[hi] - v[lo])
}

/// Percentile-bootstrap confidence interval of the median at `level` (e.g. 0.95).
///
/// Draws `resamples` samples of `samples.len()` values with replacement from a
/// `Xoshiro256PlusPlus` seeded with `seed`, takes each one's median, and returns the
/// `(1 - level) / 2` and `(1 + level) / 2` quantiles of those medians (linear
/// interpolation). The same inputs and seed always give the same interval. A single
/// sample gives `(x, x)`.
pub fn bootstrap_median_ci(
    samples: &[f64],
    level: f64,
    resamples: usize,
    seed: u64,
) -> Result<(f64, f64), StatsError> {
    const WHAT: &str = "bootstrap median CI";
    check(WHAT, 1, samples)?;
    if !(level > 0.0 && level < 1.0) {
        return Err(StatsError::BadParameter(format!(
            "bootstrap level must be in (0, 1), got {level}"
        )));
    }
    if resamples == 0 {
        return Err(StatsError::BadParameter(
            "bootstrap needs at least 1 resample".to_string(),
        ));
    }
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let n = samples.len();
    let mut draw = vec![0.0; n];
    let mut medians = Vec::with_capacity(resamples);
    for _ in 0..resamples {
        for slot in draw.iter_mut() {
            *slot = samples[rng.random_range(0..n)];
        }
        draw.sort_by(f64::total_cmp);
        medians.push(median_sorted(&draw));
    }
    medians.sort_by(f64::total_cmp);
    let alpha = (1.0 - level) / 2.0;
    Ok((
        quantile_sorted(&medians, alpha),
        quantile_sorted(&medians, 1.0 - alpha),
    ))
}

/// The interquartile mean: the mean of the middle values once `floor(n / 4)` values are
/// cut from each end of the sorted sample, exactly `scipy.stats.trim_mean(xs, 0.25)`,
/// which is rliable's `aggregate_iqm` (over every run of every game when `xs` pools
/// them). Fewer than 4 values cut nothing (the mean). `None` when empty or non-finite.
pub fn iqm(xs: &[f64]) -> Option<f64> {
    if xs.is_empty() || xs.iter().any(|x| !x.is_finite()) {
        return None;
    }
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    Some(iqm_sorted(&v))
}

fn iqm_sorted(v: &[f64]) -> f64 {
    let cut = v.len() / 4;
    let mid = &v[cut..v.len() - cut];
    mid.iter().sum::<f64>() / mid.len() as f64
}

/// The probability of improvement `P(X > Y)` of one task: the share of the pairs
/// `(x_i, y_j)` with `x_i > y_j`, ties counting one half, i.e. the Mann-Whitney `U` of
/// `x` over `n m`, as rliable's `probability_of_improvement` for one task. Counted pair
/// by pair, so the value is exact. `None` when a sample is empty.
pub fn probability_of_improvement(x: &[f64], y: &[f64]) -> Option<f64> {
    if x.is_empty() || y.is_empty() {
        return None;
    }
    let mut wins = 0.0;
    for a in x {
        for b in y {
            if a > b {
                wins += 1.0;
            } else if a == b {
                wins += 0.5;
            }
        }
    }
    Some(wins / (x.len() * y.len()) as f64)
}

/// Percentile confidence interval of `stat` under the stratified bootstrap (rliable's
/// `StratifiedBootstrap` and `StratifiedIndependentBootstrap`): every resample draws,
/// for each stratum in turn, as many values as it holds, with replacement and from it
/// alone (a stratum is one side's runs on one game: the runs are resampled within each
/// game and side, the games and sides are kept). `stat` gets the resampled strata in
/// the order given. The bounds are the `(1 - level) / 2` and `(1 + level) / 2`
/// quantiles of the `resamples` values (linear interpolation, numpy's
/// `np.percentile` default that rliable's `arch` calls). The draws come from a
/// `Xoshiro256PlusPlus` seeded with `seed`, so the interval is reproducible, but not
/// rliable's numbers bit for bit (numpy draws other indices).
pub fn stratified_bootstrap_ci(
    strata: &[&[f64]],
    mut stat: impl FnMut(&[Vec<f64>]) -> f64,
    level: f64,
    resamples: usize,
    seed: u64,
) -> Result<(f64, f64), StatsError> {
    const WHAT: &str = "stratified bootstrap CI";
    for s in strata {
        check(WHAT, 1, s)?;
    }
    if !(level > 0.0 && level < 1.0) {
        return Err(StatsError::BadParameter(format!(
            "bootstrap level must be in (0, 1), got {level}"
        )));
    }
    if resamples == 0 {
        return Err(StatsError::BadParameter(
            "bootstrap needs at least 1 resample".to_string(),
        ));
    }
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut draw: Vec<Vec<f64>> = strata.iter().map(|s| vec![0.0; s.len()]).collect();
    let mut values = Vec::with_capacity(resamples);
    for _ in 0..resamples {
        for (d, s) in draw.iter_mut().zip(strata) {
            for slot in d.iter_mut() {
                *slot = s[rng.random_range(0..s.len())];
            }
        }
        values.push(stat(&draw));
    }
    if let Some(&value) = values.iter().find(|v| !v.is_finite()) {
        return Err(StatsError::NonFinite { what: WHAT, value });
    }
    values.sort_by(f64::total_cmp);
    let alpha = (1.0 - level) / 2.0;
    Ok((
        quantile_sorted(&values, alpha),
        quantile_sorted(&values, 1.0 - alpha),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference values are scipy 1.17.1's: `ttest_rel(a, b).pvalue`,
    /// `wilcoxon(a, b, method="approx", correction=True).pvalue` for the data with
    /// ties or zeros, `wilcoxon(e, f, method="exact").pvalue` for the untied data.
    #[test]
    fn the_paired_tests_agree_with_scipy() {
        let a = [
            1200., 800., 1500., 900., 1100., 1300., 700., 1000., 1250., 950.,
        ];
        let b = [
            1000., 850., 1200., 700., 1100., 900., 650., 1050., 1000., 800.,
        ];
        let t = paired_t_test(&a, &b).unwrap();
        assert!((t.t - 2.985832270287424).abs() < 1e-12, "{t:?}");
        assert!(
            (t.p_two_sided - 0.015304051052633183).abs() < 1e-10,
            "{t:?}"
        );
        let w = wilcoxon_signed_rank(&a, &b).unwrap();
        assert_eq!((w.n, w.exact), (9, false));
        assert!((w.p_two_sided - 0.0322038783724284).abs() < 1e-10, "{w:?}");
        let c = [10., 20., 30., 40., 50., 60., 70., 80.];
        let d = [5., 25., 20., 45., 40., 50., 65., 70.];
        let t = paired_t_test(&c, &d).unwrap();
        assert!((t.p_two_sided - 0.06758329382337001).abs() < 1e-10, "{t:?}");
        let w = wilcoxon_signed_rank(&c, &d).unwrap();
        assert!((w.p_two_sided - 0.07267036753477313).abs() < 1e-10, "{w:?}");
        let e = [1., 2., 3., 4., 5., 6., 7.];
        let f = [1.5, 1.8, 3.9, 3.2, 6.5, 5.4, 7.7];
        let w = wilcoxon_signed_rank(&e, &f).unwrap();
        assert!(w.exact);
        assert!((w.p_two_sided - 0.46875).abs() < 1e-12, "{w:?}");
        let t = paired_t_test(&e, &f).unwrap();
        assert!((t.p_two_sided - 0.4046552903308336).abs() < 1e-10, "{t:?}");
        // Identical samples: nothing to test.
        assert_eq!(paired_t_test(&a, &a).unwrap().p_two_sided, 1.0);
        assert_eq!(wilcoxon_signed_rank(&a, &a).unwrap().p_two_sided, 1.0);
        assert!(paired_t_test(&a, &c).is_err());
        assert_eq!(distinct(&[1.0, 2.0, 1.0, 3.0, 3.0]), 3);
    }

    // Reference values computed once with scipy 1.17.1 (Python 3.11):
    //   scipy.stats.ttest_ind(a, b, equal_var=False)
    //   scipy.stats.mannwhitneyu(a, b, alternative='two-sided', use_continuity=True,
    //                            method='asymptotic')
    const A: [f64; 10] = [12.0, 15.5, 9.0, 20.0, 15.5, 11.0, 14.0, 18.0, 13.0, 16.0];
    const B: [f64; 12] = [
        22.0, 19.0, 25.5, 15.5, 30.0, 21.0, 24.0, 19.0, 27.0, 23.0, 20.0, 26.0,
    ];

    fn close(x: f64, y: f64, rel: f64) -> bool {
        (x - y).abs() <= rel * y.abs().max(1e-300)
    }

    #[test]
    fn welch_matches_scipy() {
        let r = welch_t_test(&A, &B).unwrap();
        assert!(close(r.t, -5.2622679415658835, 1e-12), "{r:?}");
        assert!(close(r.df, 19.993138076985577, 1e-10), "{r:?}");
        assert!(close(r.p_two_sided, 3.7764708085575735e-05, 1e-8), "{r:?}");
        let s = welch_t_test(&B, &A).unwrap();
        assert!(close(s.t, 5.2622679415658835, 1e-12));
        assert!(close(s.p_two_sided, r.p_two_sided, 1e-12));
    }

    #[test]
    fn welch_tiny_p_and_one_constant_side() {
        // c = 100..129, d = 10 + (i % 7) for i in 0..30.
        let c: Vec<f64> = (0..30).map(|i| 100.0 + i as f64).collect();
        let d: Vec<f64> = (0..30).map(|i| 10.0 + (i % 7) as f64).collect();
        let r = welch_t_test(&c, &d).unwrap();
        assert!(close(r.t, 61.57598759882137, 1e-10), "{r:?}");
        assert!(close(r.df, 32.194550720188154, 1e-10), "{r:?}");
        assert!(close(r.p_two_sided, 5.61290704288914e-35, 1e-6), "{r:?}");
        let e = [5.0; 8];
        let f = [4.0, 6.0, 5.5, 7.0, 5.0, 6.5];
        let r = welch_t_test(&e, &f).unwrap();
        assert!(close(r.t, -1.5118578920369097, 1e-12), "{r:?}");
        assert!(close(r.df, 5.0, 1e-12), "{r:?}");
        assert!(close(r.p_two_sided, 0.1909723033774898, 1e-9), "{r:?}");
    }

    #[test]
    fn welch_zero_variance_both_sides_is_deterministic() {
        let same = welch_t_test(&[3.0; 5], &[3.0; 7]).unwrap();
        assert_eq!((same.t, same.p_two_sided, same.df), (0.0, 1.0, 10.0));
        let diff = welch_t_test(&[3.0; 5], &[4.0; 7]).unwrap();
        assert_eq!(diff.p_two_sided, 0.0);
        assert_eq!(diff.t, f64::NEG_INFINITY);
    }

    #[test]
    fn welch_rejects_bad_input() {
        assert!(matches!(
            welch_t_test(&[1.0], &[1.0, 2.0]),
            Err(StatsError::TooFew { got: 1, .. })
        ));
        assert!(matches!(
            welch_t_test(&[1.0, f64::NAN], &[1.0, 2.0]),
            Err(StatsError::NonFinite { .. })
        ));
    }

    #[test]
    fn mann_whitney_matches_scipy() {
        let r = mann_whitney_u(&A, &B).unwrap();
        assert_eq!(r.u, 6.5);
        assert!(close(r.p_two_sided, 0.00046412235251860667, 1e-9), "{r:?}");
        let s = mann_whitney_u(&B, &A).unwrap();
        assert_eq!(s.u, 113.5);
        assert!(close(s.p_two_sided, r.p_two_sided, 1e-12));
        assert!(close(s.z, -r.z, 1e-12));

        let c: Vec<f64> = (0..30).map(|i| 100.0 + i as f64).collect();
        let d: Vec<f64> = (0..30).map(|i| 10.0 + (i % 7) as f64).collect();
        let r = mann_whitney_u(&c, &d).unwrap();
        assert_eq!(r.u, 900.0);
        assert!(close(r.p_two_sided, 2.853797871999687e-11, 1e-8), "{r:?}");

        let r = mann_whitney_u(&[5.0; 8], &[4.0, 6.0, 5.5, 7.0, 5.0, 6.5]).unwrap();
        assert_eq!(r.u, 12.0);
        assert!(close(r.p_two_sided, 0.08358800066215695, 1e-9), "{r:?}");
    }

    #[test]
    fn mann_whitney_all_tied_is_p_one() {
        let r = mann_whitney_u(&[2.0; 4], &[2.0; 3]).unwrap();
        assert_eq!((r.u, r.z, r.p_two_sided), (6.0, 0.0, 1.0));
    }

    #[test]
    fn percent_differences() {
        assert_eq!(percent_difference(100.0, 150.0), 50.0);
        assert_eq!(percent_difference(-200.0, -100.0), 50.0);
        assert_eq!(percent_difference(0.0, 0.0), 0.0);
        assert_eq!(percent_difference(0.0, 3.0), f64::INFINITY);
        assert_eq!(percent_difference(0.0, -3.0), f64::NEG_INFINITY);
        // The thesis' published column: Asteroids, Crazy Climber, Krull.
        assert_eq!(
            percent_difference_vs_pair_mean(2120.0, 3690.0).round(),
            54.0
        );
        assert_eq!(
            percent_difference_vs_pair_mean(68600.0, 84600.0).round(),
            21.0
        );
        assert_eq!(
            percent_difference_vs_pair_mean(10900.0, 9500.0).trunc(),
            -13.0
        );
        assert_eq!(percent_difference_vs_pair_mean(0.0, 0.0), 0.0);
    }

    #[test]
    fn medians() {
        assert_eq!(median(&[]), None);
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(median(&[1.0, f64::NAN]), None);
    }

    #[test]
    fn bootstrap_is_reproducible_and_brackets_the_median() {
        let xs: Vec<f64> = (0..25).map(|i| ((i * 37) % 25) as f64).collect();
        let a = bootstrap_median_ci(&xs, 0.95, 2000, 7).unwrap();
        let b = bootstrap_median_ci(&xs, 0.95, 2000, 7).unwrap();
        assert_eq!(a, b);
        let m = median(&xs).unwrap();
        assert!(a.0 <= m && m <= a.1, "{a:?} around {m}");
        assert!(a.0 < a.1);
        let c = bootstrap_median_ci(&xs, 0.95, 2000, 8).unwrap();
        assert!(c.0 <= m && m <= c.1);
        assert_eq!(
            bootstrap_median_ci(&[4.0], 0.95, 10, 1).unwrap(),
            (4.0, 4.0)
        );
        assert!(bootstrap_median_ci(&xs, 1.0, 10, 1).is_err());
        assert!(bootstrap_median_ci(&xs, 0.95, 0, 1).is_err());
        assert!(bootstrap_median_ci(&[], 0.95, 10, 1).is_err());
    }

    #[test]
    fn iqm_is_scipys_trim_mean_and_improvement_counts_ties_half() {
        // scipy.stats.trim_mean(x, 0.25): 8 values cut 2 each end; 5 values cut 1; 3 none.
        let x = [8.0, 1.0, 7.0, 2.0, 6.0, 3.0, 5.0, 100.0];
        assert_eq!(iqm(&x), Some((3.0 + 5.0 + 6.0 + 7.0) / 4.0));
        assert_eq!(
            iqm(&[5.0, 1.0, 9.0, 2.0, 3.0]),
            Some((2.0 + 3.0 + 5.0) / 3.0)
        );
        assert_eq!(iqm(&[1.0, 2.0, 6.0]), Some(3.0));
        assert_eq!(iqm(&[]), None);
        // U / (n m): 3 > 1, 3 > 2, 3 = 3 (a half), 1 = 1 (a half), 2 > 1.
        let p = probability_of_improvement(&[1.0, 2.0, 3.0], &[1.0, 3.0]).unwrap();
        assert_eq!(p, 3.0 / 6.0);
        let u = mann_whitney_u(&A, &B).unwrap().u;
        assert_eq!(
            probability_of_improvement(&A, &B),
            Some(u / (A.len() * B.len()) as f64)
        );
        assert_eq!(probability_of_improvement(&[], &[1.0]), None);
    }

    #[test]
    fn stratified_bootstrap_resamples_each_stratum_alone() {
        // Strata far apart: a resample's mean of stratum 0 stays within stratum 0.
        let a = [1.0, 2.0, 3.0, 4.0];
        let b = [100.0, 101.0];
        let ci =
            stratified_bootstrap_ci(&[&a, &b], |s| mean(&s[0]).unwrap(), 0.95, 2000, 3).unwrap();
        assert!(ci.0 >= 1.0 && ci.1 <= 4.0 && ci.0 < ci.1, "{ci:?}");
        let again =
            stratified_bootstrap_ci(&[&a, &b], |s| mean(&s[0]).unwrap(), 0.95, 2000, 3).unwrap();
        assert_eq!(ci, again);
        let sizes = stratified_bootstrap_ci(
            &[&a, &b],
            |s| (s[0].len() * 10 + s[1].len()) as f64,
            0.95,
            10,
            1,
        )
        .unwrap();
        assert_eq!(sizes, (42.0, 42.0));
        assert!(stratified_bootstrap_ci(&[&a, &[]], |_| 0.0, 0.95, 10, 1).is_err());
        assert!(stratified_bootstrap_ci(&[&a], |_| 0.0, 0.95, 0, 1).is_err());
    }
}
