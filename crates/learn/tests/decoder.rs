//! The decoder against an independent solver (clarabel, on the equivalent QP with slack
//! variables, built here from the problem statement), finite differences, and edge cases.

#![allow(clippy::needless_range_loop)]

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, SupportedConeT,
    ZeroConeT,
};
use lflh_core::rng::rng_for;
use lflh_learn::decoder::{DecodeError, Decoder, DecoderParams, Obstacle, Shape};
use rand::RngExt;
use std::f64::consts::PI;

const K: usize = 17;

/// A recorded-looking plan: a unicycle at random speed and turn rate, sampled at the
/// control-point times τⱼ = (j − 1)·0.15 s.
fn reference(rng: &mut impl rand::Rng) -> Vec<[f64; 2]> {
    let v: f64 = rng.random_range(0.2..1.6);
    let w: f64 = rng.random_range(-1.3..1.3);
    (0..K)
        .map(|j| {
            let t = (j as f64 - 1.0) * 0.15;
            if w.abs() < 1e-9 {
                [v * t, 0.0]
            } else {
                [v / w * (w * t).sin(), v / w * (1.0 - (w * t).cos())]
            }
        })
        .collect()
}

fn obstacles(rng: &mut impl rand::Rng, r: &[[f64; 2]], n: usize, ellipses: bool) -> Vec<Obstacle> {
    (0..n)
        .map(|_| {
            let j = rng.random_range(2..K - 2);
            let ang = rng.random_range(-PI..PI);
            let dist = rng.random_range(0.4..1.3);
            let v = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
            let tau = (j as f64 - 1.0) * 0.15;
            // Centre at τⱼ near the plan; back out p0.
            let c = [r[j][0] + dist * ang.cos(), r[j][1] + dist * ang.sin()];
            let p0 = [c[0] - v[0] * tau, c[1] - v[1] * tau];
            let shape = if ellipses {
                Shape::Ellipse([rng.random_range(0.1..0.6), rng.random_range(0.1..0.6)])
            } else {
                Shape::Circle(0.5)
            };
            Obstacle { p0, v, shape }
        })
        .collect()
}

/// The decoder problem written out as a QP over all 34 coordinates with slack variables, and
/// solved by clarabel. Independent of the decoder's own assembly: one slack per |·| hinge,
/// equality constraints for the end points, activity recomputed from the problem statement.
fn clarabel_solve(p: &DecoderParams, r: &[[f64; 2]], obs: &[Obstacle]) -> (Vec<[f64; 2]>, f64) {
    let nc = 2 * K;
    let cidx = |j: usize, a: usize| 2 * j + a;
    // Quadratic terms as (sparse affine row, weight); hinge slacks appended later.
    let mut p_dense = vec![vec![0.0; nc]; nc];
    let mut add_square = |row: &[(usize, f64)], w: f64| {
        for &(i, a) in row {
            for &(j, b) in row {
                p_dense[i][j] += 2.0 * w * a * b;
            }
        }
    };
    for a in 0..2 {
        for j in 0..K - 2 {
            add_square(
                &[
                    (cidx(j, a), 1.0),
                    (cidx(j + 1, a), -2.0),
                    (cidx(j + 2, a), 1.0),
                ],
                p.lambda_smooth,
            );
        }
        for j in 0..K - 3 {
            add_square(
                &[
                    (cidx(j, a), -1.0),
                    (cidx(j + 1, a), 3.0),
                    (cidx(j + 2, a), -3.0),
                    (cidx(j + 3, a), 1.0),
                ],
                p.lambda_smooth,
            );
        }
    }
    // Hinges: s ≥ gᵀC + h0 (possibly several linear pieces per slack), s ≥ 0, cost w·s².
    struct Hinge {
        pieces: Vec<(Vec<(usize, f64)>, f64)>,
        w: f64,
    }
    let mut hinges: Vec<Hinge> = Vec::new();
    let dt = p.knot_dt;
    for a in 0..2 {
        for j in 0..K - 1 {
            let u = vec![(cidx(j + 1, a), 1.0 / dt), (cidx(j, a), -1.0 / dt)];
            let neg: Vec<(usize, f64)> = u.iter().map(|&(i, c)| (i, -c)).collect();
            hinges.push(Hinge {
                pieces: vec![(u, -p.v_max), (neg, -p.v_max)],
                w: p.lambda_feas / (dt * dt),
            });
        }
        for j in 0..K - 2 {
            let c = 1.0 / (dt * dt);
            let u = vec![
                (cidx(j, a), c),
                (cidx(j + 1, a), -2.0 * c),
                (cidx(j + 2, a), c),
            ];
            let neg: Vec<(usize, f64)> = u.iter().map(|&(i, c)| (i, -c)).collect();
            hinges.push(Hinge {
                pieces: vec![(u, -p.a_max), (neg, -p.a_max)],
                w: p.lambda_feas,
            });
        }
    }
    for o in obs {
        for j in 0..K {
            let tau = (j as f64 - 1.0) * dt;
            let oc = [o.p0[0] + o.v[0] * tau, o.p0[1] + o.v[1] * tau];
            let rho = |d: [f64; 2]| match o.shape {
                Shape::Circle(r) => r,
                Shape::Ellipse([a, b]) => {
                    1.0 / ((d[0] / a).powi(2) + (d[1] / b).powi(2)).sqrt().max(1e-6)
                }
            };
            let f = j as f64 / 16.0;
            let l = [
                r[0][0] + f * (r[16][0] - r[0][0]),
                r[0][1] + f * (r[16][1] - r[0][1]),
            ];
            let ln = (l[0] - oc[0]).hypot(l[1] - oc[1]);
            let ld = [(l[0] - oc[0]) / ln.max(1e-6), (l[1] - oc[1]) / ln.max(1e-6)];
            if ln > rho(ld) + p.clearance {
                continue;
            }
            let rn = (r[j][0] - oc[0]).hypot(r[j][1] - oc[1]);
            let d = [
                (r[j][0] - oc[0]) / rn.max(1e-6),
                (r[j][1] - oc[1]) / rn.max(1e-6),
            ];
            let q = oc[0] * d[0] + oc[1] * d[1] + rho(d);
            // c − (⟨C, d⟩ − q) ≤ s.
            hinges.push(Hinge {
                pieces: vec![(
                    vec![(cidx(j, 0), -d[0]), (cidx(j, 1), -d[1])],
                    p.clearance + q,
                )],
                w: p.lambda_coll,
            });
        }
    }
    let nh = hinges.len();
    let n = nc + nh;
    let mut tri = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..nc {
        for j in i..nc {
            if p_dense[i][j] != 0.0 {
                tri.0.push(i);
                tri.1.push(j);
                tri.2.push(p_dense[i][j]);
            }
        }
    }
    for (k, h) in hinges.iter().enumerate() {
        tri.0.push(nc + k);
        tri.1.push(nc + k);
        tri.2.push(2.0 * h.w);
    }
    let pm = CscMatrix::new_from_triplets(n, n, tri.0, tri.1, tri.2);
    let q = vec![0.0; n];
    // Equalities first (end points), then the hinge inequalities.
    let (mut ai, mut aj, mut av, mut b) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut m = 0;
    for (j, pt) in [(0usize, r[0]), (K - 1, r[K - 1])] {
        for a in 0..2 {
            ai.push(m);
            aj.push(cidx(j, a));
            av.push(1.0);
            b.push(pt[a]);
            m += 1;
        }
    }
    let eq = m;
    for (k, h) in hinges.iter().enumerate() {
        for (row, h0) in &h.pieces {
            // gᵀC − s ≤ −h0.
            for &(i, c) in row {
                ai.push(m);
                aj.push(i);
                av.push(c);
            }
            ai.push(m);
            aj.push(nc + k);
            av.push(-1.0);
            b.push(-h0);
            m += 1;
        }
        ai.push(m);
        aj.push(nc + k);
        av.push(-1.0);
        b.push(0.0);
        m += 1;
    }
    let am = CscMatrix::new_from_triplets(m, n, ai, aj, av);
    let cones: Vec<SupportedConeT<f64>> = vec![ZeroConeT(eq), NonnegativeConeT(m - eq)];
    let settings = DefaultSettings {
        verbose: false,
        tol_gap_abs: 1e-12,
        tol_gap_rel: 1e-12,
        tol_feas: 1e-12,
        tol_ktratio: 1e-10,
        max_iter: 500,
        ..DefaultSettings::default()
    };
    let mut solver = DefaultSolver::new(&pm, &q, &am, &b, &cones, settings).unwrap();
    solver.solve();
    assert!(
        matches!(
            solver.solution.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        ),
        "clarabel: {:?}",
        solver.solution.status
    );
    let x = &solver.solution.x;
    let cp = (0..K).map(|j| [x[cidx(j, 0)], x[cidx(j, 1)]]).collect();
    (cp, solver.solution.obj_val)
}

#[test]
fn agrees_with_clarabel_on_random_problems() {
    let dec = Decoder::new(DecoderParams::default());
    let mut rng = rng_for(11, &[]);
    let mut worst = 0.0f64;
    let mut active_seen = 0;
    for case in 0..120 {
        let r = reference(&mut rng);
        let n = [0, 1, 2, 5, 10][case % 5];
        let obs = obstacles(&mut rng, &r, n, case % 2 == 1);
        let sol = dec.solve(&r, &obs).unwrap();
        active_seen += sol.active.iter().flatten().filter(|a| **a).count();
        let (cp, obj) = clarabel_solve(dec.params(), &r, &obs);
        let norm = sol
            .control_points
            .iter()
            .flatten()
            .map(|v| v * v)
            .sum::<f64>()
            .sqrt();
        let diff = sol
            .control_points
            .iter()
            .flatten()
            .zip(cp.iter().flatten())
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            .sqrt();
        let rel = diff / norm.max(1.0);
        worst = worst.max(rel);
        assert!(rel < 1e-6, "case {case}: relative difference {rel:e}");
        // Every coordinate is a variable there, so its objective is J itself, up to the
        // interior-point method's slack tolerance: ours must be no worse, and close.
        assert!(
            sol.objective <= obj + 1e-9,
            "case {case}: J {} vs clarabel {obj}",
            sol.objective
        );
        assert!(
            obj - sol.objective <= 1e-5 * (1.0 + obj.abs()),
            "case {case}: J {} vs clarabel {obj}",
            sol.objective
        );
    }
    assert!(
        active_seen > 100,
        "the random problems should exercise the collision terms"
    );
    eprintln!("decoder vs clarabel: worst relative difference {worst:.1e}");
}

#[test]
fn gradients_match_finite_differences() {
    let dec = Decoder::new(DecoderParams::default());
    let mut rng = rng_for(5, &[]);
    let mut checked = 0;
    for case in 0..40 {
        let r = reference(&mut rng);
        let obs = obstacles(&mut rng, &r, 1 + case % 4, case % 2 == 1);
        let upstream: Vec<[f64; 2]> = (0..K)
            .map(|_| [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)])
            .collect();
        let sol = dec.solve(&r, &obs).unwrap();
        let grads = dec.backward(&obs, &sol, &upstream).unwrap();
        let loss = |o: &[Obstacle]| -> Option<(f64, Vec<bool>, Vec<Vec<bool>>)> {
            let s = dec.solve(&r, o).ok()?;
            let l = s
                .control_points
                .iter()
                .zip(&upstream)
                .map(|(c, g)| c[0] * g[0] + c[1] * g[1])
                .sum();
            Some((l, s.pattern(), s.active))
        };
        for i in 0..obs.len() {
            for param in 0..6 {
                let analytic = match param {
                    0 | 1 => grads[i].p0[param],
                    2 | 3 => grads[i].v[param - 2],
                    _ => grads[i].shape[param - 4],
                };
                if param == 5 && matches!(obs[i].shape, Shape::Circle(_)) {
                    continue;
                }
                let h = 1e-6;
                let bump = |s: f64| {
                    let mut o = obs.clone();
                    match param {
                        0 | 1 => o[i].p0[param] += s,
                        2 | 3 => o[i].v[param - 2] += s,
                        _ => match &mut o[i].shape {
                            Shape::Circle(r) => *r += s,
                            Shape::Ellipse(ab) => ab[param - 4] += s,
                        },
                    }
                    o
                };
                let (Some(lp), Some(lm)) = (loss(&bump(h)), loss(&bump(-h))) else {
                    continue;
                };
                // Only where the solution is differentiable: the same pieces on both sides.
                if lp.1 != lm.1 || lp.2 != lm.2 || lp.1 != sol.pattern() {
                    continue;
                }
                let fd = (lp.0 - lm.0) / (2.0 * h);
                let tol = 1e-5 * (1.0 + fd.abs().max(analytic.abs()));
                assert!(
                    (fd - analytic).abs() < tol,
                    "case {case}, obstacle {i}, param {param}: analytic {analytic} fd {fd}"
                );
                if analytic.abs() > 1e-6 {
                    checked += 1;
                }
            }
        }
    }
    assert!(
        checked > 60,
        "only {checked} non-trivial gradients were checked"
    );
}

#[test]
fn edge_cases_neither_panic_nor_return_nan() {
    let dec = Decoder::new(DecoderParams::default());
    let mut rng = rng_for(3, &[]);
    let r = reference(&mut rng);
    // An obstacle centred exactly on a reference point (d degenerates to the zero vector).
    for shape in [Shape::Circle(0.5), Shape::Ellipse([0.3, 0.5])] {
        let on = Obstacle {
            p0: [r[5][0], r[5][1]],
            v: [0.0, 0.0],
            shape,
        };
        let sol = dec.solve(&r, &[on]).unwrap();
        assert!(sol.control_points.iter().flatten().all(|v| v.is_finite()));
        let g = dec.backward(&[on], &sol, &vec![[1.0, 1.0]; K]).unwrap();
        assert!(g.iter().all(|g| {
            g.p0.iter()
                .chain(&g.v)
                .chain(&g.shape)
                .all(|v| v.is_finite())
        }));
    }
    // Coincident points: the robot stood still.
    let still = vec![[0.3, -0.2]; K];
    let ob = Obstacle {
        p0: [0.5, 0.0],
        v: [0.0, 0.1],
        shape: Shape::Circle(0.5),
    };
    let sol = dec.solve(&still, &[ob]).unwrap();
    assert!(sol.control_points.iter().flatten().all(|v| v.is_finite()));
    // Every obstacle far away: nothing active, and the result is the smoothness optimum
    // (the recorded plan's own straight-line fit is not special; compare with no obstacles).
    let far: Vec<Obstacle> = (0..10)
        .map(|i| Obstacle {
            p0: [50.0 + i as f64, 50.0],
            v: [0.0, 0.0],
            shape: Shape::Circle(0.5),
        })
        .collect();
    let a = dec.solve(&r, &far).unwrap();
    let b = dec.solve(&r, &[]).unwrap();
    assert!(a.active.iter().flatten().all(|x| !x));
    assert_eq!(a.control_points, b.control_points);
    let g = dec.backward(&far, &a, &vec![[1.0, 0.0]; K]).unwrap();
    assert!(g.iter().all(|g| g.p0 == [0.0, 0.0] && g.v == [0.0, 0.0]));
    // Non-finite input is an error, not a NaN answer.
    let mut bad = r.clone();
    bad[3][1] = f64::NAN;
    assert!(matches!(
        dec.solve(&bad, &[]),
        Err(DecodeError::NonFinite(_))
    ));
    let nan_ob = Obstacle {
        p0: [f64::INFINITY, 0.0],
        v: [0.0, 0.0],
        shape: Shape::Circle(0.5),
    };
    assert!(matches!(
        dec.solve(&r, &[nan_ob]),
        Err(DecodeError::NonFinite(_))
    ));
    let zero = Obstacle {
        p0: [0.0, 0.0],
        v: [0.0, 0.0],
        shape: Shape::Circle(0.0),
    };
    assert!(matches!(
        dec.solve(&r, &[zero]),
        Err(DecodeError::BadSize(0))
    ));
}

#[test]
fn an_obstacle_pushes_the_plan_away() {
    // A straight plan along x and a disc just beside it: the re-plan bends away.
    let dec = Decoder::new(DecoderParams::default());
    let r: Vec<[f64; 2]> = (0..K).map(|j| [(j as f64 - 1.0) * 0.15, 0.0]).collect();
    let ob = Obstacle {
        p0: [1.2, 0.6],
        v: [0.0, 0.0],
        shape: Shape::Circle(0.5),
    };
    let sol = dec.solve(&r, &[ob]).unwrap();
    let mid = sol.control_points[9];
    assert!(mid[1] < -0.05, "{mid:?}");
    // It moves away from the obstacle: no control point comes closer to the disc's centre
    // than the recorded plan's point was, and the middle ones (where the disc is within
    // clearance) move clearly away.
    let o = [1.2, 0.6];
    let dist = |p: [f64; 2]| (p[0] - o[0]).hypot(p[1] - o[1]);
    for (j, (c, rj)) in sol.control_points.iter().zip(&r).enumerate() {
        assert!(
            dist(*c) >= dist(*rj) - 1e-9,
            "control point {j}: {c:?} vs {rj:?}"
        );
    }
    assert!(dist(mid) > dist(r[9]) + 0.05, "{mid:?}");
    // Without it the re-plan is the straight plan itself.
    let free = dec.solve(&r, &[]).unwrap();
    assert!(free.control_points.iter().all(|c| c[1].abs() < 1e-12));
}

#[test]
fn try_new_refuses_constants_that_cannot_solve() {
    // knot_dt = 0 gave null gradients and "0 failed" before the constants were checked.
    let bad = DecoderParams {
        knot_dt: 0.0,
        ..Default::default()
    };
    let e = Decoder::try_new(bad).expect_err("refused");
    assert!(e.to_string().contains("knot_dt"), "{e}");
    assert!(Decoder::try_new(DecoderParams::default()).is_ok());
}
