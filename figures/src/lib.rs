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

/// The font family every figure's text uses (DejaVu Sans, compiled in).
const FONT: &str = "sans-serif";

/// A plotters error as text.
fn e<E: std::fmt::Debug>(e: E) -> String {
    format!("{e:?}")
}

/// Draw `$draw(root, args...)` into `<dir>/<name>.png` and `.svg`.
macro_rules! both {
    ($dir:expr, $name:expr, $size:expr, $draw:ident $(, $arg:expr)*) => {{
        $crate::draw::fonts();
        let name: &str = $name;
        let png = $dir.join(format!("{name}.png"));
        let svg = $dir.join(format!("{name}.svg"));
        let fail = |m: String| $crate::draw::DrawError { name: name.to_string(), message: m };
        {
            let root = ::plotters::prelude::BitMapBackend::new(&png, $size).into_drawing_area();
            root.fill(&::plotters::style::WHITE).map_err($crate::e).map_err(fail)?;
            $draw(&root $(, $arg)*).map_err(fail)?;
            root.present().map_err($crate::e).map_err(fail)?;
        }
        {
            let root = ::plotters::prelude::SVGBackend::new(&svg, $size).into_drawing_area();
            root.fill(&::plotters::style::WHITE).map_err($crate::e).map_err(fail)?;
            $draw(&root $(, $arg)*).map_err(fail)?;
            root.present().map_err($crate::e).map_err(fail)?;
        }
        Ok::<Vec<::std::path::PathBuf>, $crate::draw::DrawError>(vec![png, svg])
    }};
}

pub mod data;
pub mod draw;
pub mod hopper;
pub mod rally;
pub mod record;

pub use draw::{DrawError, write_all};
