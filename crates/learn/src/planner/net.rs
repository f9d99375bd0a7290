//! The planner networks (burn, for training) and their plain-Rust twins (for deployment).
//!
//! - Dyna-LfLH: a two-layer ReLU RNN, hidden 256, over the L scans (each scaled by 1/clip),
//!   then leaky ReLU of the last hidden state, concatenated with the local goal, and a linear
//!   layer to (v, ω);
//! - LfLH: an MLP 722 → 256 → 256 → 2 (leaky ReLU) on the last scan and the goal.
//!
//! [`FastNet`] holds the same weights as plain f32 matrices: one control step runs without a
//! tensor library, in a few hundred microseconds at most, and is what the deployed planner
//! uses. The tests check that both give the same outputs.

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::{leaky_relu, relu};
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

/// Which network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// The Dyna-LfLH RNN over a scan history.
    DynaLflh,
    /// The LfLH MLP on one scan.
    Lflh,
    /// Behaviour cloning: the Dyna-LfLH network trained on an expert's data.
    Bc,
}

impl Method {
    /// Whether the method uses the RNN.
    pub fn is_rnn(self) -> bool {
        !matches!(self, Method::Lflh)
    }
}

const HIDDEN: usize = 256;
const SLOPE: f64 = 0.01;

/// The Dyna-LfLH RNN.
#[derive(Module, Debug)]
pub struct Rnn {
    in1: Linear,
    rec1: Linear,
    in2: Linear,
    rec2: Linear,
    out: Linear,
}

/// The LfLH MLP.
#[derive(Module, Debug)]
pub struct Mlp {
    l1: Linear,
    l2: Linear,
    out: Linear,
}

/// A planner network of either kind.
#[derive(Module, Debug)]
pub struct PlannerNet {
    rnn: Option<Rnn>,
    mlp: Option<Mlp>,
    /// The goal also enters the RNN's first layer at every step.
    #[module(skip)]
    goal_in: bool,
    /// Beams per sector of the min-pooling in front of the first layer (1 = none).
    #[module(skip)]
    pool: usize,
}

impl PlannerNet {
    /// A fresh network whose weights depend only on `seed`. burn draws initial values lazily
    /// from a process-wide generator, so seeding and drawing happen under one lock.
    pub fn seeded(method: Method, beams: usize, seed: u64, device: &Device) -> Self {
        Self::seeded_with(method, beams, Arch::default(), seed, device)
    }

    /// [`PlannerNet::seeded`] with the architecture's options ([`Arch`]).
    pub fn seeded_with(
        method: Method,
        beams: usize,
        arch: Arch,
        seed: u64,
        device: &Device,
    ) -> Self {
        let _g = crate::INIT_LOCK.lock().unwrap_or_else(|e| e.into_inner());
        device.seed(seed);
        let net = PlannerNet::new_with(method, beams, arch, device);
        // Touch every parameter while the generator is ours.
        let _ = net.forward(
            Tensor::<3>::zeros([1, 1, beams], device),
            Tensor::<2>::zeros([1, 2], device),
        );
        net
    }

    /// A network for `beams`-beam scans whose parameters are drawn later, on first use, from
    /// the device's shared generator (use [`PlannerNet::seeded`] for reproducible weights).
    pub fn new(method: Method, beams: usize, device: &Device) -> Self {
        Self::new_with(method, beams, Arch::default(), device)
    }

    /// [`PlannerNet::new`] with the architecture's options. `beams` must be a multiple of
    /// `arch.pool`.
    pub fn new_with(method: Method, beams: usize, arch: Arch, device: &Device) -> Self {
        let pool = arch.pool.max(1);
        let cells = beams.div_ceil(pool);
        let goal_at_input = arch.goal_at_input;
        if method.is_rnn() {
            let inputs = cells + if goal_at_input { 2 } else { 0 };
            PlannerNet {
                rnn: Some(Rnn {
                    in1: LinearConfig::new(inputs, HIDDEN).init(device),
                    rec1: LinearConfig::new(HIDDEN, HIDDEN)
                        .with_bias(false)
                        .init(device),
                    in2: LinearConfig::new(HIDDEN, HIDDEN).init(device),
                    rec2: LinearConfig::new(HIDDEN, HIDDEN)
                        .with_bias(false)
                        .init(device),
                    out: LinearConfig::new(HIDDEN + 2, 2).init(device),
                }),
                mlp: None,
                goal_in: goal_at_input,
                pool,
            }
        } else {
            PlannerNet {
                rnn: None,
                mlp: Some(Mlp {
                    l1: LinearConfig::new(cells + 2, HIDDEN).init(device),
                    l2: LinearConfig::new(HIDDEN, HIDDEN).init(device),
                    out: LinearConfig::new(HIDDEN, 2).init(device),
                }),
                goal_in: false,
                pool,
            }
        }
    }

    /// (v, ω) [B, 2] from scans [B, L, beams] (already scaled to 0 … 1) and goals [B, 2].
    pub fn forward(&self, scans: Tensor<3>, goal: Tensor<2>) -> Tensor<2> {
        let scans = if self.pool > 1 {
            // Min-pool sectors of `pool` beams: the nearest return of each sector.
            let [b, l, beams] = scans.dims();
            let cells = beams / self.pool;
            scans
                .reshape([b, l, cells, self.pool])
                .min_dim(3)
                .reshape([b, l, cells])
        } else {
            scans
        };
        let [b, l, beams] = scans.dims();
        if let Some(r) = &self.rnn {
            let dev = scans.device();
            let mut h1 = Tensor::<2>::zeros([b, HIDDEN], &dev);
            let mut h2 = Tensor::<2>::zeros([b, HIDDEN], &dev);
            let goal_in = self.goal_in;
            for t in 0..l {
                let mut x = scans
                    .clone()
                    .slice([0..b, t..t + 1, 0..beams])
                    .reshape([b, beams]);
                if goal_in {
                    x = Tensor::cat(vec![x, goal.clone()], 1);
                }
                h1 = relu(r.in1.forward(x) + r.rec1.forward(h1));
                h2 = relu(r.in2.forward(h1.clone()) + r.rec2.forward(h2));
            }
            let z = Tensor::cat(vec![leaky_relu(h2, SLOPE), goal], 1);
            r.out.forward(z)
        } else {
            let m = self.mlp.as_ref().expect("one of the two");
            let x = scans.slice([0..b, l - 1..l, 0..beams]).reshape([b, beams]);
            let z = Tensor::cat(vec![x, goal], 1);
            let z = leaky_relu(m.l1.forward(z), SLOPE);
            let z = leaky_relu(m.l2.forward(z), SLOPE);
            m.out.forward(z)
        }
    }

    /// The plain-Rust copy of the weights.
    pub fn fast(&self) -> FastNet {
        let dense = |l: &Linear| Dense::from_linear(l);
        match (&self.rnn, &self.mlp) {
            (Some(r), _) => FastNet::Rnn {
                pool: self.pool,
                goal_in: self.goal_in,
                in1: dense(&r.in1),
                rec1: dense(&r.rec1),
                in2: dense(&r.in2),
                rec2: dense(&r.rec2),
                out: dense(&r.out),
            },
            (None, Some(m)) => FastNet::Mlp {
                pool: self.pool,
                l1: dense(&m.l1),
                l2: dense(&m.l2),
                out: dense(&m.out),
            },
            _ => unreachable!("a network has one of the two"),
        }
    }
}

/// A dense layer y = W x + b with W stored row by row (one row per output).
#[derive(Debug, Clone, PartialEq)]
pub struct Dense {
    /// Inputs.
    pub inputs: usize,
    /// Outputs.
    pub outputs: usize,
    /// W, outputs × inputs.
    pub w: Vec<f32>,
    /// b (zeros when the layer has none).
    pub b: Vec<f32>,
}

impl Dense {
    fn from_linear(l: &Linear) -> Self {
        // burn stores the weight as [inputs, outputs].
        let w = l.weight.val();
        let [inputs, outputs] = w.dims();
        let wt: Vec<f32> = w.to_data().try_to_vec::<f32>().expect("f32 weights");
        let mut rows = vec![0f32; inputs * outputs];
        for i in 0..inputs {
            for o in 0..outputs {
                rows[o * inputs + i] = wt[i * outputs + o];
            }
        }
        let b = match &l.bias {
            Some(b) => b.val().to_data().try_to_vec::<f32>().expect("f32 bias"),
            None => vec![0.0; outputs],
        };
        Dense {
            inputs,
            outputs,
            w: rows,
            b,
        }
    }

    /// y += W x (y must hold the bias or a running sum).
    #[inline]
    fn accumulate(&self, x: &[f32], y: &mut [f32]) {
        debug_assert_eq!(x.len(), self.inputs);
        for (o, yo) in y.iter_mut().enumerate() {
            let row = &self.w[o * self.inputs..(o + 1) * self.inputs];
            *yo += dot(row, x);
        }
    }

    /// y = W x + b.
    pub fn apply(&self, x: &[f32], y: &mut [f32]) {
        y.copy_from_slice(&self.b);
        self.accumulate(x, y);
    }
}

/// A dot product written so that the compiler vectorises it (eight independent sums).
#[inline]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0f32; 8];
    let n = a.len() / 8 * 8;
    for (ca, cb) in a[..n].chunks_exact(8).zip(b[..n].chunks_exact(8)) {
        for k in 0..8 {
            acc[k] += ca[k] * cb[k];
        }
    }
    let mut s: f32 = acc.iter().sum();
    for k in n..a.len() {
        s += a[k] * b[k];
    }
    s
}

/// The network as plain matrices, for deployment.
#[derive(Debug, Clone, PartialEq)]
pub enum FastNet {
    /// Dyna-LfLH RNN.
    Rnn {
        /// Beams per min-pooled sector (1 = none).
        pool: usize,
        /// Whether the goal is part of layer 1's input (its last two columns).
        goal_in: bool,
        /// Input projection of layer 1.
        in1: Dense,
        /// Recurrence of layer 1.
        rec1: Dense,
        /// Input projection of layer 2.
        in2: Dense,
        /// Recurrence of layer 2.
        rec2: Dense,
        /// Output layer on [leaky ReLU(h₂), goal].
        out: Dense,
    },
    /// LfLH MLP.
    Mlp {
        /// Beams per min-pooled sector (1 = none).
        pool: usize,
        /// First layer on [scan, goal].
        l1: Dense,
        /// Second layer.
        l2: Dense,
        /// Output layer.
        out: Dense,
    },
}

/// Min-pools sectors of `pool` beams (the nearest return of each; the last sector may be
/// shorter); `pool` ≤ 1 keeps the scan.
pub fn pool_scan(scan: &[f32], pool: usize) -> std::borrow::Cow<'_, [f32]> {
    if pool <= 1 {
        return std::borrow::Cow::Borrowed(scan);
    }
    std::borrow::Cow::Owned(
        scan.chunks(pool)
            .map(|c| c.iter().copied().fold(f32::INFINITY, f32::min))
            .collect(),
    )
}

/// Options of the network's shape (all off: the paper's).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Arch {
    /// The goal also enters the RNN's first layer at every step.
    pub goal_at_input: bool,
    /// Min-pool the scan in sectors of this many beams first (1 = none).
    pub pool: usize,
}

impl Default for Arch {
    fn default() -> Self {
        Arch {
            goal_at_input: false,
            pool: 1,
        }
    }
}

fn leaky(v: &mut [f32]) {
    for x in v {
        if *x < 0.0 {
            *x *= SLOPE as f32;
        }
    }
}

impl FastNet {
    /// The RNN's first-layer input projection W·x + b of one scaled scan (`None` for the MLP).
    /// A deployed planner computes it once per scan, when the scan joins the history, instead
    /// of once per control step.
    pub fn project(&self, scan: &[f32]) -> Option<Vec<f32>> {
        match self {
            FastNet::Rnn {
                in1, goal_in, pool, ..
            } => {
                let pooled = pool_scan(scan, *pool);
                let scan = pooled.as_ref();
                let mut a = in1.b.clone();
                if *goal_in {
                    // The scan part only; the goal's two columns are added per step.
                    for (o, ao) in a.iter_mut().enumerate() {
                        let row = &in1.w[o * in1.inputs..o * in1.inputs + scan.len()];
                        *ao += dot(row, scan);
                    }
                } else {
                    in1.accumulate(scan, &mut a);
                }
                Some(a)
            }
            FastNet::Mlp { .. } => None,
        }
    }

    /// The RNN's output from the input projections of its L scans ([`FastNet::project`]).
    pub fn forward_projected(&self, proj: &[&[f32]], goal: [f32; 2]) -> [f32; 2] {
        let FastNet::Rnn {
            goal_in,
            in1,
            pool: _,
            rec1,
            in2,
            rec2,
            out,
        } = self
        else {
            panic!("forward_projected is for the RNN");
        };
        let mut h1 = vec![0f32; HIDDEN];
        let mut h2 = vec![0f32; HIDDEN];
        let mut a = vec![0f32; HIDDEN];
        for p in proj {
            a.copy_from_slice(p);
            if *goal_in {
                let n = in1.inputs - 2;
                for (o, ao) in a.iter_mut().enumerate() {
                    let row = &in1.w[o * in1.inputs + n..(o + 1) * in1.inputs];
                    *ao += row[0] * goal[0] + row[1] * goal[1];
                }
            }
            rec1.accumulate(&h1, &mut a);
            for (h, v) in h1.iter_mut().zip(&a) {
                *h = v.max(0.0);
            }
            in2.apply(&h1, &mut a);
            rec2.accumulate(&h2, &mut a);
            for (h, v) in h2.iter_mut().zip(&a) {
                *h = v.max(0.0);
            }
        }
        leaky(&mut h2);
        h2.extend_from_slice(&goal);
        let mut y = [0f32; 2];
        out.apply(&h2, &mut y);
        y
    }

    /// (v, ω) for one data point: `scans` are L scaled scans, oldest first.
    pub fn forward(&self, scans: &[&[f32]], goal: [f32; 2]) -> [f32; 2] {
        match self {
            FastNet::Rnn { .. } => {
                let proj: Vec<Vec<f32>> = scans
                    .iter()
                    .map(|x| self.project(x).expect("an RNN"))
                    .collect();
                let refs: Vec<&[f32]> = proj.iter().map(|p| p.as_slice()).collect();
                self.forward_projected(&refs, goal)
            }
            FastNet::Mlp { l1, l2, out, pool } => {
                let mut x = pool_scan(scans.last().expect("one scan"), *pool).into_owned();
                x.extend_from_slice(&goal);
                let mut a = vec![0f32; HIDDEN];
                l1.apply(&x, &mut a);
                leaky(&mut a);
                let mut b = vec![0f32; HIDDEN];
                l2.apply(&a, &mut b);
                leaky(&mut b);
                let mut y = [0f32; 2];
                out.apply(&b, &mut y);
                y
            }
        }
    }
}

/// Scans [B, L, beams] as a tensor, scaled by 1/clip.
pub fn scans_tensor(
    scans: &[f32],
    b: usize,
    l: usize,
    beams: usize,
    clip: f32,
    device: &Device,
) -> Tensor<3> {
    let v: Vec<f32> = scans.iter().map(|r| r / clip).collect();
    Tensor::from_data(TensorData::new(v, [b, l, beams]), device)
}
