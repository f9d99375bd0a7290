//! The decoder's JSON interface (`dyna-lflh hallucinate decode`): a file of decode problems in,
//! one solution (or one error) per problem out.
//!
//! The file is `{"params": {…DecoderParams…}, "problems": [{"reference": [[x, y] × 17],
//! "obstacles": [{"p0", "v", "radius" | "semi_axes"}], "upstream": [[gx, gy] × 17]?}]}`; each
//! solution has `control_points`, `objective`, `active` and, with `upstream`, `grad` (one
//! `{p0, v, radius | semi_axes}` per obstacle). A malformed problem gives an `error` entry and
//! leaves the others alone; malformed parameters refuse the whole file.

use crate::decoder::{Decoder, DecoderParams, Obstacle, Shape};
use rayon::prelude::*;
use serde::Deserialize;
use serde_json::{Value, json};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct DecodeInput {
    #[serde(default)]
    params: DecoderParams,
    problems: Vec<Value>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ProblemJson {
    reference: Vec<[f64; 2]>,
    #[serde(default)]
    obstacles: Vec<ObstacleJson>,
    upstream: Option<Vec<[f64; 2]>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ObstacleJson {
    p0: [f64; 2],
    #[serde(default)]
    v: [f64; 2],
    radius: Option<f64>,
    semi_axes: Option<[f64; 2]>,
}

/// Reference points of a decode problem in the JSON interface.
pub const REFERENCE_POINTS: usize = 17;

/// JSON numbers cannot be NaN; non-finite input arrives as `null` or strings, which serde
/// rejects per problem, so one bad problem never stops the others.
pub fn solve_problem(dec: &Decoder, v: &Value) -> Value {
    let p: ProblemJson = match serde_json::from_value(v.clone()) {
        Ok(p) => p,
        Err(e) => return json!({ "error": format!("malformed problem: {e}") }),
    };
    // The interface is the paper's plan window: r₀ … r₁₆ (the library's decoder takes any
    // length ≥ 4).
    if p.reference.len() != REFERENCE_POINTS {
        return json!({
            "error": format!(
                "reference must have {REFERENCE_POINTS} points (r0 … r16), got {}",
                p.reference.len()
            )
        });
    }
    let mut obs = Vec::with_capacity(p.obstacles.len());
    for (i, o) in p.obstacles.iter().enumerate() {
        let shape = match (o.radius, o.semi_axes) {
            (Some(r), None) => Shape::Circle(r),
            (None, Some(ab)) => Shape::Ellipse(ab),
            _ => {
                return json!({
                    "error": format!("obstacle {i} needs exactly one of \"radius\" and \"semi_axes\"")
                });
            }
        };
        obs.push(Obstacle {
            p0: o.p0,
            v: o.v,
            shape,
        });
    }
    let sol = match dec.solve(&p.reference, &obs) {
        Ok(s) => s,
        Err(e) => return json!({ "error": e.to_string() }),
    };
    let active: Vec<Vec<u8>> = sol
        .active
        .iter()
        .map(|r| r.iter().map(|&a| a as u8).collect())
        .collect();
    let mut out = json!({
        "control_points": sol.control_points,
        "objective": sol.objective,
        "active": active,
    });
    if let Some(up) = &p.upstream {
        match dec.backward(&obs, &sol, up) {
            Ok(g) => {
                let grads: Vec<Value> = g
                    .iter()
                    .zip(&obs)
                    .map(|(g, o)| match o.shape {
                        Shape::Circle(_) => json!({"p0": g.p0, "v": g.v, "radius": g.shape[0]}),
                        Shape::Ellipse(_) => json!({"p0": g.p0, "v": g.v, "semi_axes": g.shape}),
                    })
                    .collect();
                out["grad"] = Value::Array(grads);
            }
            Err(e) => return json!({ "error": e.to_string() }),
        }
    }
    out
}

/// Why a decode file cannot be solved at all (a problem of it that fails gets its own
/// `error` entry instead).
#[derive(Debug, thiserror::Error)]
pub enum DecodeFileError {
    /// The text is not a decode file.
    #[error("not a decoder problem file: {0}")]
    Format(#[from] serde_json::Error),
    /// The decoder's parameters are refused.
    #[error("params: {0}")]
    Params(#[from] lflh_core::InvalidSetting),
}

/// Solves every problem of a decode file's text, in parallel, in order. Errors only for a file
/// that is not a decode file or whose parameters are invalid.
pub fn solve_file(text: &str) -> Result<Vec<Value>, DecodeFileError> {
    let input: DecodeInput = serde_json::from_str(text)?;
    let dec = Decoder::try_new(input.params)?;
    Ok(input
        .problems
        .par_iter()
        .map(|p| solve_problem(&dec, p))
        .collect())
}
