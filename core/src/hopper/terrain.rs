//! The ground: stones with flat tops.

use serde::{Deserialize, Serialize};

/// One stone: its top spans `x_left..=x_right` at height `top`. Either edge
/// may be infinite (an unbounded stone, such as flat ground).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Stone {
    /// Left edge, cm (may be -inf).
    pub x_left: f64,
    /// Right edge, cm (may be +inf).
    pub x_right: f64,
    /// Height of the top, cm.
    pub top: f64,
}

impl Stone {
    /// Flat ground at height 0.
    pub const GROUND: Stone = Stone {
        x_left: f64::NEG_INFINITY,
        x_right: f64::INFINITY,
        top: 0.0,
    };

    /// True when `x` is on the top, edges included.
    #[inline(always)]
    pub fn contains(&self, x: f64) -> bool {
        self.x_left <= x && x <= self.x_right
    }

    /// Distance from `x` to the nearer edge (infinite for an unbounded
    /// stone; negative outside).
    #[inline(always)]
    pub fn edge_distance(&self, x: f64) -> f64 {
        (x - self.x_left).min(self.x_right - x)
    }
}

/// Terrain refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TerrainError {
    /// A stone's top is not finite, or an edge is NaN.
    #[error("stone {stone}: {what}")]
    NotFinite {
        /// Which stone, 0-based.
        stone: usize,
        /// What is wrong.
        what: &'static str,
    },
    /// A stone's left edge is not left of its right edge.
    #[error("stone {stone} is inverted or empty: x_left {x_left} >= x_right {x_right}")]
    Inverted {
        /// Which stone.
        stone: usize,
        /// Left edge.
        x_left: f64,
        /// Right edge.
        x_right: f64,
    },
    /// Two stones overlap (touching edges are allowed).
    #[error("stones {a} and {b} overlap")]
    Overlap {
        /// One stone.
        a: usize,
        /// The other.
        b: usize,
    },
    /// More stones than a request may carry.
    #[error("{0} stones; at most {MAX_STONES}")]
    TooMany(usize),
}

/// The most stones a terrain may have.
pub const MAX_STONES: usize = 256;

/// A validated terrain: stones that do not overlap, in the order given
/// (footholds name stones by that index).
#[derive(Debug, Clone, PartialEq)]
pub struct Terrain {
    stones: Vec<Stone>,
}

impl Default for Terrain {
    fn default() -> Self {
        Self::flat()
    }
}

impl Terrain {
    /// Flat ground: one unbounded stone with its top at 0.
    pub fn flat() -> Self {
        Self {
            stones: vec![Stone::GROUND],
        }
    }

    /// Check stones: finite tops, edges not NaN, x_left < x_right, no two
    /// overlapping. An empty list is flat ground.
    ///
    /// ```
    /// use flatland_core::hopper::{Stone, Terrain};
    /// let ok = Terrain::new(vec![
    ///     Stone { x_left: -10.0, x_right: 5.0, top: 0.0 },
    ///     Stone { x_left: 8.0, x_right: 13.0, top: 2.0 },
    /// ]);
    /// assert!(ok.is_ok());
    /// let overlap = Terrain::new(vec![
    ///     Stone { x_left: 0.0, x_right: 5.0, top: 0.0 },
    ///     Stone { x_left: 4.0, x_right: 9.0, top: 1.0 },
    /// ]);
    /// assert!(overlap.is_err());
    /// ```
    pub fn new(stones: Vec<Stone>) -> Result<Self, TerrainError> {
        if stones.is_empty() {
            return Ok(Self::flat());
        }
        if stones.len() > MAX_STONES {
            return Err(TerrainError::TooMany(stones.len()));
        }
        for (i, s) in stones.iter().enumerate() {
            if !s.top.is_finite() {
                return Err(TerrainError::NotFinite {
                    stone: i,
                    what: "top is not a finite number",
                });
            }
            if s.x_left.is_nan() || s.x_right.is_nan() {
                return Err(TerrainError::NotFinite {
                    stone: i,
                    what: "an edge is NaN",
                });
            }
            if !(s.x_left < s.x_right) {
                return Err(TerrainError::Inverted {
                    stone: i,
                    x_left: s.x_left,
                    x_right: s.x_right,
                });
            }
        }
        for a in 0..stones.len() {
            for b in a + 1..stones.len() {
                let (p, q) = (stones[a], stones[b]);
                if p.x_left < q.x_right && q.x_left < p.x_right {
                    return Err(TerrainError::Overlap { a, b });
                }
            }
        }
        Ok(Self { stones })
    }

    /// The stones.
    pub fn stones(&self) -> &[Stone] {
        &self.stones
    }

    /// The stone whose top spans `x` and is highest there, if any.
    pub fn under(&self, x: f64) -> Option<(usize, &Stone)> {
        self.stones
            .iter()
            .enumerate()
            .filter(|(_, s)| s.contains(x))
            .max_by(|a, b| a.1.top.total_cmp(&b.1.top))
    }

    /// The highest top of the stones reaching within `half` of `x` either
    /// side (edges included), or -inf over none: what a leg of length
    /// `half` about a hip at `x` can touch.
    #[inline]
    pub fn highest_within(&self, x: f64, half: f64) -> f64 {
        self.stones
            .iter()
            .filter(|s| s.x_right >= x - half && s.x_left <= x + half)
            .fold(f64::NEG_INFINITY, |m, s| m.max(s.top))
    }

    /// True for one unbounded stone (flat ground at some height).
    pub fn is_flat(&self) -> bool {
        self.stones.len() == 1
            && self.stones[0].x_left == f64::NEG_INFINITY
            && self.stones[0].x_right == f64::INFINITY
    }
}
