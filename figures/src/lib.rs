//! `flatland-figures`: the paper's figures of sections 3 and 5, made again
//! from our model and planners, as PNG and SVG (`flatland figures --out
//! DIR`). [`data`] computes what each figure shows (tests check that, not
//! pixels); [`draw`] draws it with the DejaVu font compiled in, so no
//! system library or font is needed.
//!
//! ```no_run
//! let m = flatland_figures::data::objective_map(flatland_core::Weights::ONE_BAT, 50);
//! assert!(m.min.2.is_finite());
//! ```

pub mod data;
pub mod draw;
pub mod record;

pub use draw::{DrawError, write_all};
