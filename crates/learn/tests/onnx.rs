//! The exported ONNX networks, run by an independent runtime (onnxruntime, through Python),
//! against the Rust planner's own forward pass.

use lflh_learn::Device;
use lflh_learn::planner::net::{Arch, Method, PlannerNet};
use lflh_learn::planner::onnx::{export, export_risk};
use rand::RngExt;
use std::path::PathBuf;
use std::process::Command;

/// An interpreter with onnxruntime and numpy, or `None` (after saying so).
fn python() -> Option<PathBuf> {
    lflh_core::fixture::python_with(
        "onnxruntime, numpy",
        "`pip install onnxruntime numpy` (.ci/run does)",
    )
}

const RUN: &str = r#"
import json, sys
import numpy as np
import onnxruntime as ort
model, inputs = sys.argv[1], json.load(open(sys.argv[2]))
s = ort.InferenceSession(model, providers=["CPUExecutionProvider"])
scans = np.array(inputs["scans"], dtype=np.float32).reshape(inputs["shape"])
goal = np.array(inputs["goal"], dtype=np.float32).reshape(inputs["shape"][0], -1)
(out,) = s.run(None, {"scans": scans, "goal": goal})
print(json.dumps(out.astype(float).ravel().tolist()))
"#;

#[test]
fn onnx_export_matches_the_rust_network() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let script = dir.path().join("run.py");
    std::fs::write(&script, RUN).unwrap();
    let device = Device::default();
    let pooled = Arch {
        goal_at_input: true,
        pool: 8,
        ..Arch::default()
    };
    let patches = Arch {
        encoder: lflh_learn::planner::net::Encoder::Patches,
        pool: 8,
        ..Arch::default()
    };
    for (method, l, arch) in [
        // Risk heads (their logits are the output).
        (
            Method::DynaLflh,
            5usize,
            Arch {
                bins: [5, 9],
                ..patches
            },
        ),
        (
            Method::DynaLflh,
            5usize,
            Arch {
                bins: [5, 9],
                ..pooled
            },
        ),
        (Method::DynaLflh, 5usize, patches),
        (
            Method::DynaLflh,
            5usize,
            Arch {
                context: 4,
                ..pooled
            },
        ),
        (
            Method::DynaLflh,
            5usize,
            Arch {
                context: 4,
                ..patches
            },
        ),
        (
            Method::Lflh,
            1,
            Arch {
                history: 1,
                ..patches
            },
        ),
        (Method::DynaLflh, 5usize, Arch::default()),
        (Method::DynaLflh, 1, Arch::default()),
        (Method::Lflh, 1, Arch::default()),
        (Method::DynaLflh, 5, pooled),
        (
            Method::Lflh,
            1,
            Arch {
                pool: 8,
                ..Arch::default()
            },
        ),
    ] {
        let fast = PlannerNet::seeded_with(method, 720, arch, 17, &device).fast();
        let risk = arch.bins != [0, 0];
        let bytes = if risk {
            export_risk(&fast, l, 720, 5.0)
        } else {
            export(&fast, l, 720, 5.0).unwrap()
        };
        let k_out = if risk { arch.bins[0] * arch.bins[1] } else { 2 };
        let model = dir.path().join(format!(
            "{method:?}-{l}-{}-{}-{}-{}.onnx",
            arch.pool, arch.goal_at_input, arch.context, arch.bins[0]
        ));
        std::fs::write(&model, &bytes).unwrap();
        let mut rng = lflh_core::rng::rng_for(5, &[l as u64]);
        let b = 3;
        // Ranges beyond the clip too: the graph clips them itself.
        let scans: Vec<f32> = (0..b * l * 720)
            .map(|_| rng.random_range(0.1..8.0f32))
            .collect();
        let c = arch.context;
        let goal: Vec<f32> = (0..b)
            .flat_map(|_| {
                let a = rng.random_range(-3.0..3.0f32);
                let v = [
                    a.cos(),
                    a.sin(),
                    rng.random_range(0.0..1.0f32),
                    rng.random_range(-1.5..1.5f32),
                ];
                v[..c].to_vec()
            })
            .collect();
        let inputs = dir.path().join("in.json");
        std::fs::write(
            &inputs,
            serde_json::json!({"scans": scans, "goal": goal, "shape": [b, l, 720]}).to_string(),
        )
        .unwrap();
        let o = Command::new(&py)
            .arg(&script)
            .arg(&model)
            .arg(&inputs)
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "onnxruntime failed on {method:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let got: Vec<f64> = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(got.len(), k_out * b);
        for k in 0..b {
            let scaled: Vec<Vec<f32>> = (0..l)
                .map(|t| {
                    scans[(k * l + t) * 720..(k * l + t + 1) * 720]
                        .iter()
                        .map(|r| r.min(5.0) / 5.0)
                        .collect()
                })
                .collect();
            let refs: Vec<&[f32]> = scaled.iter().map(|v| v.as_slice()).collect();
            let g = &goal[c * k..c * (k + 1)];
            let want = if risk {
                fast.outputs(&refs, g)
            } else {
                fast.forward(&refs, g).to_vec()
            };
            for j in 0..k_out {
                assert!(
                    (got[k_out * k + j] - want[j] as f64).abs() < 1e-5,
                    "{method:?} L={l} risk {risk}: onnxruntime {:?} vs Rust {want:?}",
                    &got[k_out * k..k_out * (k + 1)]
                );
            }
        }
    }
}

#[test]
fn the_categorical_head_is_refused_with_a_reason() {
    let device = Device::default();
    let arch = Arch {
        bins: [6, 13],
        ..Arch::default()
    };
    let fast = PlannerNet::seeded_with(Method::DynaLflh, 720, arch, 17, &device).fast();
    let e = export(&fast, 5, 720, 5.0).unwrap_err().to_string();
    assert!(e.contains("categorical head (6 × 13 bins)"), "{e}");
}
