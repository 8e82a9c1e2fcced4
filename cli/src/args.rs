//! Argument types shared by several subcommands.

use anyhow::{Context, bail};
use clap::Args;
use flatland_core::{DiskState, LimitsSpec, ParamsSpec, TableBounds};

/// Parse "a,b,c" into numbers; the message names the flag.
pub fn numbers(text: &str, flag: &str) -> anyhow::Result<Vec<f64>> {
    text.split(',')
        .map(|s| {
            s.trim()
                .parse::<f64>()
                .with_context(|| format!("{flag}: {s:?} is not a number"))
        })
        .collect()
}

/// Parse exactly six numbers as a disk state.
pub fn state(text: &str, flag: &str) -> anyhow::Result<DiskState> {
    let v = numbers(text, flag)?;
    let Ok(a) = <[f64; 6]>::try_from(v.as_slice()) else {
        bail!(
            "{flag} needs 6 numbers x,y,phi,xd,yd,phid (cm, rad, cm/s, rad/s), got {}",
            v.len()
        );
    };
    Ok(DiskState::from_array(a))
}

/// Overrides of the model parameters (paper section 5.1 defaults).
#[derive(Debug, Clone, Args)]
pub struct ModelArgs {
    /// Gravity along y, cm/s^2.
    #[arg(long, allow_hyphen_values = true)]
    pub gravity: Option<f64>,
    /// Disk radius R, cm.
    #[arg(long, allow_hyphen_values = true)]
    pub radius: Option<f64>,
    /// Radius of gyration squared rho^2, cm^2 (default: uniform disk, R^2/2).
    #[arg(long, allow_hyphen_values = true)]
    pub gyration_sq: Option<f64>,
    /// Batter offset h, cm.
    #[arg(long, allow_hyphen_values = true)]
    pub batter_offset: Option<f64>,
    /// Restitution e, in (0, 1].
    #[arg(long, allow_hyphen_values = true)]
    pub restitution: Option<f64>,
    /// Friction mu, >= 0.
    #[arg(long, allow_hyphen_values = true)]
    pub friction: Option<f64>,
}

impl ModelArgs {
    /// The paper's parameters with these overrides (not yet validated).
    pub fn spec(&self) -> ParamsSpec {
        let d = ParamsSpec::default();
        ParamsSpec {
            gravity: self.gravity.unwrap_or(d.gravity),
            radius: self.radius.unwrap_or(d.radius),
            gyration_sq: self.gyration_sq.or(d.gyration_sq),
            batter_offset: self.batter_offset.unwrap_or(d.batter_offset),
            restitution: self.restitution.unwrap_or(d.restitution),
            friction: self.friction.unwrap_or(d.friction),
        }
    }
}

/// Overrides of the feasible region (DESIGN.md defaults).
#[derive(Debug, Clone, Args)]
pub struct LimitArgs {
    /// Minimum flight time, s.
    #[arg(long, allow_hyphen_values = true)]
    pub min_flight: Option<f64>,
    /// Batter velocity lower bound (strict), rad/s.
    #[arg(long, allow_hyphen_values = true)]
    pub theta_dot_min: Option<f64>,
    /// Batter velocity upper bound (strict), rad/s.
    #[arg(long, allow_hyphen_values = true)]
    pub theta_dot_max: Option<f64>,
    /// Bound on |theta| at impact, rad.
    #[arg(long, allow_hyphen_values = true)]
    pub max_abs_theta: Option<f64>,
    /// Bound on the contact's distance from the pivot along the batter, cm.
    #[arg(long, allow_hyphen_values = true)]
    pub max_reach: Option<f64>,
    /// The table the disk's centre stays on, in the plan's frame:
    /// X_MIN,X_MAX,Y_MIN,Y_MAX cm (`inf`/`-inf` for no edge), or `none`
    /// [-30,120,-40,120: the simulated table].
    #[arg(long, allow_hyphen_values = true, value_parser = table_arg)]
    pub table: Option<TableBounds>,
    /// Every flight after a bat stays this far inside the table's edges, cm [5].
    #[arg(long, allow_hyphen_values = true)]
    pub table_margin: Option<f64>,
}

/// `--table`: four numbers or `none`.
fn table_arg(s: &str) -> Result<TableBounds, String> {
    if s == "none" {
        return Ok(TableBounds::UNBOUNDED);
    }
    let v = numbers(s, "--table").map_err(|e| format!("{e:#}"))?;
    let a: [f64; 4] = v
        .try_into()
        .map_err(|_| "--table takes X_MIN,X_MAX,Y_MIN,Y_MAX or none".to_string())?;
    TableBounds::from_array(a)
        .validate()
        .map_err(|e| e.to_string())
}

impl LimitArgs {
    /// DESIGN.md's limits with these overrides (not yet validated).
    pub fn spec(&self) -> LimitsSpec {
        let d = LimitsSpec::default();
        LimitsSpec {
            min_flight: self.min_flight.unwrap_or(d.min_flight),
            theta_dot_min: self.theta_dot_min.unwrap_or(d.theta_dot_min),
            theta_dot_max: self.theta_dot_max.unwrap_or(d.theta_dot_max),
            max_abs_theta: self.max_abs_theta.unwrap_or(d.max_abs_theta),
            max_reach: self.max_reach.unwrap_or(d.max_reach),
            table: self.table.unwrap_or(d.table),
            table_margin: self.table_margin.unwrap_or(d.table_margin),
        }
    }
}
