//! Summaries of measured samples: the one percentile every report uses (the
//! benches, the bridge's loop report, the scenarios' distributions), so a
//! "p99" means the same thing everywhere.
//!
//! Decided: the nearest-rank percentile on the sorted sample, the value at
//! index round((n - 1) q). It is a sample value (no interpolation between
//! two latencies that never happened), p0 is the minimum and p100 the
//! maximum.

/// The `q` quantile (0..=1) of `sorted` (ascending), `None` when empty.
pub fn percentile(sorted: &[f64], q: f64) -> Option<f64> {
    if sorted.is_empty() || !(0.0..=1.0).contains(&q) {
        return None;
    }
    sorted
        .get(((sorted.len() - 1) as f64 * q).round() as usize)
        .copied()
}

/// Sorts `v` ascending (NaN last) and returns it.
pub fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

/// Percentiles of a sample, in the sample's unit.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Spread {
    /// How many.
    pub count: usize,
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest.
    pub max: f64,
}

impl Spread {
    /// From values (sorted here); all zero when empty.
    pub fn of(v: Vec<f64>) -> Self {
        let v = sorted(v);
        let at = |q| percentile(&v, q).unwrap_or(0.0);
        Self {
            count: v.len(),
            p50: at(0.5),
            p99: at(0.99),
            max: at(1.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_on_the_sorted_sample() {
        let v: Vec<f64> = (1..=101).map(f64::from).collect();
        assert_eq!(percentile(&v, 0.5), Some(51.0));
        assert_eq!(percentile(&v, 0.99), Some(100.0));
        assert_eq!(percentile(&v, 1.0), Some(101.0));
        assert_eq!(percentile(&v, 0.0), Some(1.0));
        assert_eq!(percentile(&[], 0.5), None);
        assert_eq!(percentile(&v, 1.5), None);
        assert_eq!(percentile(&v, f64::NAN), None);
    }

    #[test]
    fn spread_sorts_and_summarises() {
        let s = Spread::of(vec![3.0, 1.0, 2.0]);
        assert_eq!((s.count, s.p50, s.p99, s.max), (3, 2.0, 3.0, 3.0));
        assert_eq!(Spread::of(Vec::new()), Spread::default());
    }
}
