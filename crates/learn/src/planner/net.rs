//! The planner networks (burn, for training) and their plain-Rust twins (for deployment).
//!
//! - Dyna-LfLH: a two-layer ReLU RNN, hidden 256, over the L scans (each scaled by 1/clip),
//!   then leaky ReLU of the last hidden state, concatenated with the local goal, and a linear
//!   layer to (v, ω);
//! - LfLH: an MLP 722 → 256 → 256 → 2 (leaky ReLU) on the last scan and the goal.
//!
//! A third network, of our own (`Arch::encoder = patches`, not the paper's), shares its
//! first layers across bearings: the scan history is cut into overlapping angular patches
//! (2·`pool` beams wide, every `pool` beams, all L scans of each), one small MLP (32 → 32,
//! ReLU) encodes every patch with the same weights, and an MLP on the patch features and the
//! goal (256, 256, ReLU) gives (v, ω). A dense first layer must learn to see an obstacle at
//! every bearing separately; the shared patch encoder learns it once.
//!
//! Either may end in a categorical head instead of (v, ω) ([`Arch::bins`], not the paper's):
//! logits over a grid of K_v × K_ω commands, trained with the cross-entropy of a two-hot
//! (bilinear) target, and decoded as the probability-weighted mean of the most likely bin and
//! its neighbours. A regression on the mean squared error answers a situation with two good
//! commands (round an obstacle on the left or on the right) with their mean, straight into
//! it; the categorical head keeps one of the modes.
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

    /// The planner-spec prefix of the method (`dyna-lflh:DIR`, `lflh:DIR`, `bc:DIR`).
    pub fn spec_name(self) -> &'static str {
        match self {
            Method::DynaLflh => "dyna-lflh",
            Method::Lflh => "lflh",
            Method::Bc => "bc",
        }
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

/// The shared patch encoder and its head.
#[derive(Module, Debug)]
pub struct Patches {
    p1: Linear,
    p2: Linear,
    h1: Linear,
    h2: Linear,
    out: Linear,
}

/// Features per patch of the patch encoder.
pub const PATCH_FEATURES: usize = 32;

/// Which network reads the scans.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Encoder {
    /// The method's own network (the paper's: the RNN for Dyna-LfLH and BC, the MLP for LfLH).
    #[default]
    Method,
    /// The shared patch encoder over all L scans.
    Patches,
}

/// A planner network of either kind.
#[derive(Module, Debug)]
pub struct PlannerNet {
    rnn: Option<Rnn>,
    mlp: Option<Mlp>,
    patches: Option<Patches>,
    /// The goal also enters the RNN's first layer at every step.
    #[module(skip)]
    goal_in: bool,
    /// Beams per sector of the min-pooling in front of the first layer (1 = none).
    #[module(skip)]
    pool: usize,
    /// Bins of the categorical head ([0, 0]: the (v, ω) regression).
    #[module(skip)]
    bins: [usize; 2],
    /// Width of the non-scan input ([`Arch::context`]).
    #[module(skip)]
    context: usize,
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
            Tensor::<3>::zeros([1, arch.history.max(1), beams], device),
            Tensor::<2>::zeros([1, arch.context], device),
        );
        crate::ckpt::sequential_param_ids(net)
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
        // The goal (and, with the velocity input, the robot's velocity) beside the scans.
        let ctx = arch.context;
        let bins = arch.bins;
        let outputs = head_outputs(bins) * arch.levels.max(1);
        if arch.encoder == Encoder::Patches {
            return PlannerNet {
                rnn: None,
                mlp: None,
                patches: Some(Patches {
                    p1: LinearConfig::new(arch.history * 2 * pool, PATCH_FEATURES).init(device),
                    p2: LinearConfig::new(PATCH_FEATURES, PATCH_FEATURES).init(device),
                    h1: LinearConfig::new(cells * PATCH_FEATURES + ctx, HIDDEN).init(device),
                    h2: LinearConfig::new(HIDDEN, HIDDEN).init(device),
                    out: LinearConfig::new(HIDDEN + ctx, outputs).init(device),
                }),
                goal_in: false,
                pool,
                bins,
                context: ctx,
            };
        }
        if method.is_rnn() {
            let inputs = cells + if goal_at_input { ctx } else { 0 };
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
                    out: LinearConfig::new(HIDDEN + ctx, outputs).init(device),
                }),
                mlp: None,
                patches: None,
                goal_in: goal_at_input,
                pool,
                bins,
                context: ctx,
            }
        } else {
            PlannerNet {
                rnn: None,
                mlp: Some(Mlp {
                    l1: LinearConfig::new(cells + ctx, HIDDEN).init(device),
                    l2: LinearConfig::new(HIDDEN, HIDDEN).init(device),
                    out: LinearConfig::new(HIDDEN, outputs).init(device),
                }),
                patches: None,
                goal_in: false,
                pool,
                bins,
                context: ctx,
            }
        }
    }

    /// The categorical head's bins ([0, 0] for the regression).
    pub fn bins(&self) -> [usize; 2] {
        self.bins
    }

    /// (v, ω) [B, 2] from scans [B, L, beams] (already scaled to 0 … 1) and goals [B, 2]
    /// (goals and velocities [B, 4] with [`Arch::context`] 4); with the categorical head,
    /// its logits [B, K_v·K_ω] (v-major) instead.
    pub fn forward(&self, scans: Tensor<3>, goal: Tensor<2>) -> Tensor<2> {
        if let Some(m) = &self.patches {
            let [b, l, n] = scans.dims();
            let s = self.pool;
            let cells = n / s;
            let dev = scans.device();
            // Patch c holds beams [c·s, c·s + 2s) of every scan; beyond the last beam, the
            // range is the clip (nothing seen).
            let a = scans.reshape([b, l, cells, s]);
            let pad = Tensor::<4>::ones([b, l, 1, s], &dev);
            let next = Tensor::cat(vec![a.clone().slice([0..b, 0..l, 1..cells, 0..s]), pad], 2);
            let p = Tensor::cat(vec![a, next], 3)
                .swap_dims(1, 2)
                .reshape([b * cells, l * 2 * s]);
            let f = relu(m.p1.forward(p));
            let f = relu(m.p2.forward(f)).reshape([b, cells * PATCH_FEATURES]);
            let z = relu(m.h1.forward(Tensor::cat(vec![f, goal.clone()], 1)));
            let z = relu(m.h2.forward(z));
            return m.out.forward(Tensor::cat(vec![z, goal], 1));
        }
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
        if let Some(m) = &self.patches {
            return FastNet::Patches {
                pool: self.pool,
                bins: self.bins,
                p1: dense(&m.p1),
                p2: dense(&m.p2),
                h1: dense(&m.h1),
                h2: dense(&m.h2),
                out: dense(&m.out),
            };
        }
        match (&self.rnn, &self.mlp) {
            (Some(r), _) => FastNet::Rnn {
                pool: self.pool,
                bins: self.bins,
                goal_in: self.goal_in,
                in1: dense(&r.in1),
                rec1: dense(&r.rec1),
                in2: dense(&r.in2),
                rec2: dense(&r.rec2),
                out: dense(&r.out),
            },
            (None, Some(m)) => FastNet::Mlp {
                pool: self.pool,
                bins: self.bins,
                context: self.context,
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
        self.accumulate_n([x], [y]);
    }

    /// y_k += W x_k for N inputs, W read once for all of them where the CPU has AVX2.
    #[inline]
    fn accumulate_n<const N: usize>(&self, x: [&[f32]; N], y: [&mut [f32]; N]) {
        debug_assert!(x.iter().all(|x| x.len() == self.inputs));
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU reports AVX2.
            unsafe { matvec_avx2::<4, N>(&self.w, x, y) };
            return;
        }
        for (x, y) in x.into_iter().zip(y) {
            matvec(&self.w, x, y);
        }
    }

    /// y = W x + b.
    pub fn apply(&self, x: &[f32], y: &mut [f32]) {
        y.copy_from_slice(&self.b);
        self.accumulate(x, y);
    }

    /// y_k = W x_k + b for two inputs, bit for bit what [`Dense::apply`] gives each, with W
    /// read once for both where the CPU has AVX2.
    pub fn apply2(&self, x: [&[f32]; 2], mut y: [&mut [f32]; 2]) {
        for y in y.iter_mut() {
            y.copy_from_slice(&self.b);
        }
        self.accumulate_n(x, y);
    }

    /// y_k = W x_k + b for any number of inputs, bit for bit what [`Dense::apply`] gives
    /// each: W is read once per four inputs (then two, one for the rest) where the CPU
    /// has AVX2, which turns a layer too large for the cache from a stream of W per input
    /// into arithmetic.
    pub fn apply_many(&self, x: &[&[f32]]) -> Vec<Vec<f32>> {
        let mut y: Vec<Vec<f32>> = x.iter().map(|_| self.b.clone()).collect();
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            assert!(
                x.iter().all(|x| x.len() == self.inputs),
                "inputs of the layer's width"
            );
            let mut k = 0;
            // SAFETY (every call below): the CPU reports AVX2.
            while k + 4 <= x.len() {
                let (xs, ys) = (&x[k..k + 4], &mut y[k..k + 4]);
                let ys: [&mut [f32]; 4] = split_rows(ys);
                unsafe { matvec_avx2::<2, 4>(&self.w, std::array::from_fn(|i| xs[i]), ys) };
                k += 4;
            }
            if k + 2 <= x.len() {
                let (xs, ys) = (&x[k..k + 2], &mut y[k..k + 2]);
                let ys: [&mut [f32]; 2] = split_rows(ys);
                unsafe { matvec_avx2::<4, 2>(&self.w, [xs[0], xs[1]], ys) };
                k += 2;
            }
            if k < x.len() {
                unsafe { matvec_avx2::<4, 1>(&self.w, [x[k]], [&mut y[k]]) };
            }
            return y;
        }
        for (x, y) in x.iter().zip(y.iter_mut()) {
            matvec(&self.w, x, y);
        }
        y
    }
}

/// N rows of a batch's outputs as N slices, for the N-input kernel.
fn split_rows<const N: usize>(ys: &mut [Vec<f32>]) -> [&mut [f32]; N] {
    let mut it = ys.iter_mut();
    std::array::from_fn(|_| it.next().expect("N rows").as_mut_slice())
}

/// y += W x for row-major W (one row per output), eight independent sums per row.
#[inline(always)]
fn matvec(w: &[f32], x: &[f32], y: &mut [f32]) {
    for (yo, row) in y.iter_mut().zip(w.chunks_exact(x.len())) {
        *yo += dot(row, x);
    }
}

/// [`matvec`] with AVX2 for N inputs at once (y_k += W x_k): the same eight sums per row in
/// one register (so the same result bit for bit: a multiply, then an add, no fused
/// multiply–add), R rows at a time. One row's register is one chain of dependent additions,
/// paced by the adder's latency; R rows give R independent chains over each load of x,
/// and every input reuses each load of a row, so W streams from memory once for all N.
/// R · N accumulators must fit the sixteen registers beside a row and the inputs: R = 4 for
/// one or two inputs, R = 2 for four.
/// Written with intrinsics because the compiler's own vectorisation of the four-row loop
/// pairs the rows' lanes instead.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn matvec_avx2<const R: usize, const N: usize>(w: &[f32], x: [&[f32]; N], y: [&mut [f32]; N]) {
    use std::arch::x86_64::{_mm256_add_ps, _mm256_loadu_ps, _mm256_mul_ps, _mm256_setzero_ps};
    const { assert!(N > 0 && R > 0, "at least one input and one row per block") };
    let (n, rows) = (x[0].len(), y[0].len());
    assert!(
        x.iter().all(|x| x.len() == n) && y.iter().all(|y| y.len() == rows),
        "inputs of one width, outputs of one length"
    );
    assert!(w.len() >= rows * n, "W has a row per output");
    let chunks = n / 8;
    let tail = chunks * 8;
    let mut o = 0;
    while o + R <= rows {
        let mut r: [&[f32]; R] = [&[]; R];
        for (i, ri) in r.iter_mut().enumerate() {
            *ri = &w[(o + i) * n..(o + i + 1) * n];
        }
        let mut acc = [[_mm256_setzero_ps(); R]; N];
        // Plain loops, not `array::from_fn`: its closure does not carry this function's target
        // feature, so the loads inside it were not inlined at larger N.
        let mut xv = [_mm256_setzero_ps(); N];
        for c in 0..chunks {
            for v in 0..N {
                // SAFETY: c·8 + 8 ≤ tail ≤ n, the length of every input and of each row.
                xv[v] = unsafe { _mm256_loadu_ps(x[v].as_ptr().add(c * 8)) };
            }
            for i in 0..R {
                // SAFETY: as above.
                let wv = unsafe { _mm256_loadu_ps(r[i].as_ptr().add(c * 8)) };
                for v in 0..N {
                    acc[v][i] = _mm256_add_ps(acc[v][i], _mm256_mul_ps(wv, xv[v]));
                }
            }
        }
        for v in 0..N {
            for i in 0..R {
                y[v][o + i] += finish_row(acc[v][i], r[i], x[v], tail);
            }
        }
        o += R;
    }
    for (k, row) in w[o * n..rows * n].chunks_exact(n.max(1)).enumerate() {
        for v in 0..N {
            y[v][o + k] += dot(row, x[v]);
        }
    }
}

/// A row's dot product from its eight partial sums `a` (columns before `tail`): [`dot`]'s
/// reduction and tail, in its order.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
fn finish_row(a: std::arch::x86_64::__m256, row: &[f32], x: &[f32], tail: usize) -> f32 {
    let mut lanes = [0f32; 8];
    // SAFETY: `lanes` holds eight f32.
    unsafe { std::arch::x86_64::_mm256_storeu_ps(lanes.as_mut_ptr(), a) };
    let mut s: f32 = lanes.iter().sum();
    for k in tail..row.len() {
        s += row[k] * x[k];
    }
    s
}

/// A dot product written so that the compiler vectorises it (eight independent sums).
#[inline(always)]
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
        /// Bins of the categorical head ([0, 0]: regression).
        bins: [usize; 2],
        /// Whether the goal is part of layer 1's input (its last columns).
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
    /// The shared patch encoder ([`Encoder::Patches`]).
    Patches {
        /// Beams between patch starts (a patch is twice as wide).
        pool: usize,
        /// Bins of the categorical head ([0, 0]: regression).
        bins: [usize; 2],
        /// Patch layer 1 (L·2·pool → 32).
        p1: Dense,
        /// Patch layer 2 (32 → 32).
        p2: Dense,
        /// Head layer 1 on [patch features, goal].
        h1: Dense,
        /// Head layer 2.
        h2: Dense,
        /// Output layer on [head, goal].
        out: Dense,
    },
    /// LfLH MLP.
    Mlp {
        /// Beams per min-pooled sector (1 = none).
        pool: usize,
        /// Bins of the categorical head ([0, 0]: regression).
        bins: [usize; 2],
        /// Width of the non-scan input (2, or 4 with the velocity).
        context: usize,
        /// First layer on [scan, goal].
        l1: Dense,
        /// Second layer.
        l2: Dense,
        /// Output layer.
        out: Dense,
    },
}

impl FastNet {
    /// Multiply–adds of one forward pass over `history` scans of `beams` beams: the dense
    /// layers' weights times the times each is applied (the patch layers once per patch, the
    /// RNN's layers once per scan), for arithmetic-rate figures.
    pub fn multiply_adds(&self, history: usize, beams: usize) -> usize {
        let size = |d: &Dense| d.inputs * d.outputs;
        match self {
            FastNet::Patches {
                pool,
                p1,
                p2,
                h1,
                h2,
                out,
                ..
            } => beams / pool * (size(p1) + size(p2)) + size(h1) + size(h2) + size(out),
            FastNet::Rnn {
                in1,
                rec1,
                in2,
                rec2,
                out,
                ..
            } => history * (size(in1) + size(rec1) + size(in2) + size(rec2)) + size(out),
            FastNet::Mlp { l1, l2, out, .. } => size(l1) + size(l2) + size(out),
        }
    }

    /// The patch encoder's last-layer outputs for L scaled scans.
    fn patches_outputs(&self, scans: &[&[f32]], goal: &[f32]) -> Vec<f32> {
        let f = self.patch_features(scans, goal);
        let FastNet::Patches { h1, .. } = self else {
            unreachable!("called on the patch encoder only");
        };
        let mut z1 = vec![0f32; HIDDEN];
        h1.apply(&f, &mut z1);
        self.patches_head(z1, goal)
    }

    /// The patch encoder's features of L scaled scans: every patch's, then the goal (head
    /// layer 1's input).
    pub(crate) fn patch_features(&self, scans: &[&[f32]], goal: &[f32]) -> Vec<f32> {
        let FastNet::Patches { pool, p1, p2, .. } = self else {
            unreachable!("called on the patch encoder only");
        };
        let s = *pool;
        let n = scans[0].len();
        let cells = n / s;
        let mut x = vec![0f32; scans.len() * 2 * s];
        let mut a = vec![0f32; PATCH_FEATURES];
        let mut f = vec![0f32; cells * PATCH_FEATURES + goal.len()];
        for c in 0..cells {
            // The patch's inputs scan by scan: beams c·s … c·s + 2s, the clip beyond the end.
            for (t, scan) in scans.iter().enumerate() {
                for j in 0..2 * s {
                    let k = c * s + j;
                    x[t * 2 * s + j] = if k < cells * s { scan[k] } else { 1.0 };
                }
            }
            p1.apply(&x, &mut a);
            relu_in_place(&mut a);
            let fc = &mut f[c * PATCH_FEATURES..(c + 1) * PATCH_FEATURES];
            p2.apply(&a, fc);
            relu_in_place(fc);
        }
        f[cells * PATCH_FEATURES..].copy_from_slice(goal);
        f
    }

    /// The patch encoder's head after layer 1 (`z1` = layer 1's W·f + b): the last layers'
    /// outputs.
    fn patches_head(&self, mut z1: Vec<f32>, goal: &[f32]) -> Vec<f32> {
        let FastNet::Patches { h2, out, .. } = self else {
            unreachable!("called on the patch encoder only");
        };
        relu_in_place(&mut z1);
        let mut z2 = vec![0f32; HIDDEN + goal.len()];
        h2.apply(&z1, &mut z2[..HIDDEN]);
        relu_in_place(&mut z2[..HIDDEN]);
        z2[HIDDEN..].copy_from_slice(goal);
        let mut y = vec![0f32; out.outputs];
        out.apply(&z2, &mut y);
        y
    }

    /// The last layer's outputs of two inputs (scans and non-scan input each), bit for bit
    /// what two calls of [`FastNet::outputs`] give. The patch encoder's largest layer (head
    /// layer 1, 2.9 MB of weights, streamed from memory) is read once for both
    /// ([`FastNet::patches_outputs_many`]): what the mirror average's two passes cost.
    pub fn outputs_pair(&self, a: (&[&[f32]], &[f32]), b: (&[&[f32]], &[f32])) -> [Vec<f32>; 2] {
        if !self.is_patches() {
            return [self.outputs(a.0, a.1), self.outputs(b.0, b.1)];
        }
        let (fa, fb) = (self.patch_features(a.0, a.1), self.patch_features(b.0, b.1));
        let [ya, yb]: [Vec<f32>; 2] = self
            .patches_outputs_many(&[&fa, &fb], &[a.1, b.1])
            .try_into()
            .expect("two outputs of two inputs");
        [ya, yb]
    }
}

impl FastNet {
    /// Whether the network is the patch encoder, whose head layer 1 can be shared by many
    /// inputs ([`FastNet::patches_outputs_many`]).
    pub fn is_patches(&self) -> bool {
        matches!(self, FastNet::Patches { .. })
    }

    /// The patch encoder's last-layer outputs for many inputs given as their features
    /// ([`FastNet::patch_features`]) and non-scan inputs, bit for bit what
    /// [`FastNet::outputs`] gives each: head layer 1 (2.9 MB of weights) is read once per
    /// four inputs ([`Dense::apply_many`]) instead of once per input.
    pub(crate) fn patches_outputs_many(
        &self,
        features: &[&[f32]],
        goals: &[&[f32]],
    ) -> Vec<Vec<f32>> {
        let FastNet::Patches { h1, .. } = self else {
            unreachable!("called on the patch encoder only");
        };
        h1.apply_many(features)
            .into_iter()
            .zip(goals)
            .map(|(z1, g)| self.patches_head(z1, g))
            .collect()
    }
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
    /// A categorical head over K_v × K_ω command bins ([0, 0]: the (v, ω) regression).
    pub bins: [usize; 2],
    /// Which network reads the scans.
    pub encoder: Encoder,
    /// Scans per data point (the patch encoder's input size depends on it).
    pub history: usize,
    /// Width of the non-scan input: 2 (the goal) or 4 (goal and the robot's velocity,
    /// [`crate::planner::data::DatasetConfig::velocity_input`]).
    pub context: usize,
    /// Outputs per bin: a risk head's look-ahead levels
    /// ([`crate::planner::data::DatasetConfig::risk_levels`]; 1 otherwise).
    pub levels: usize,
}

impl Default for Arch {
    fn default() -> Self {
        Arch {
            goal_at_input: false,
            pool: 1,
            bins: [0, 0],
            encoder: Encoder::Method,
            history: 5,
            context: 2,
            levels: 1,
        }
    }
}

/// Speed range of the categorical head's bins (m/s): the robot's forward range.
pub const BIN_V: [f32; 2] = [0.0, 1.0];
/// Yaw-rate range of the categorical head's bins (rad/s).
pub const BIN_OMEGA: [f32; 2] = [-1.57, 1.57];

/// Outputs of the last layer: 2, or K_v·K_ω for the categorical head.
pub fn head_outputs(bins: [usize; 2]) -> usize {
    if is_categorical(bins) {
        bins[0] * bins[1]
    } else {
        2
    }
}

/// Whether `bins` selects the categorical head (both at least 2; [0, 0] is the regression).
pub fn is_categorical(bins: [usize; 2]) -> bool {
    bins[0] >= 2 && bins[1] >= 2
}

/// Centre of bin `k` of `n` spread evenly over `range` (ends included).
pub fn bin_centre(range: [f32; 2], n: usize, k: usize) -> f32 {
    range[0] + (range[1] - range[0]) * k as f32 / (n - 1) as f32
}

/// The two neighbouring bins of `x` and the weight of the upper one (`x` clamped to the range).
fn split(range: [f32; 2], n: usize, x: f32) -> (usize, f32) {
    let u = ((x - range[0]) / (range[1] - range[0])).clamp(0.0, 1.0) * (n - 1) as f32;
    let i = (u.floor() as usize).min(n - 2);
    (i, u - i as f32)
}

/// The two-hot target of `cmd` over the K_v × K_ω grid (v-major) into `out`: bilinear
/// weights on the four bins round it, so its mean over the bin centres is `cmd` (clamped to
/// the grid's ranges).
pub fn two_hot(bins: [usize; 2], cmd: [f32; 2], out: &mut [f32]) {
    let [nv, nw] = bins;
    debug_assert_eq!(out.len(), nv * nw);
    out.fill(0.0);
    let (i, fv) = split(BIN_V, nv, cmd[0]);
    let (j, fw) = split(BIN_OMEGA, nw, cmd[1]);
    for (di, wv) in [(0, 1.0 - fv), (1, fv)] {
        for (dj, ww) in [(0, 1.0 - fw), (1, fw)] {
            out[(i + di) * nw + j + dj] += wv * ww;
        }
    }
}

/// The command of categorical logits (v-major): the most likely bin, refined by the
/// probability-weighted mean of the bin centres in its 3 × 3 neighbourhood.
pub fn decode_bins(bins: [usize; 2], logits: &[f32]) -> [f32; 2] {
    let [nv, nw] = bins;
    let (best, _) = logits
        .iter()
        .enumerate()
        .fold((0, f32::NEG_INFINITY), |(bi, bl), (i, &l)| {
            if l > bl { (i, l) } else { (bi, bl) }
        });
    let (bi, bj) = (best / nw, best % nw);
    let top = logits[best];
    let (mut sum, mut v, mut w) = (0f32, 0f32, 0f32);
    for i in bi.saturating_sub(1)..=(bi + 1).min(nv - 1) {
        for j in bj.saturating_sub(1)..=(bj + 1).min(nw - 1) {
            // Relative to the top logit, so the exponentials cannot overflow.
            let p = (logits[i * nw + j] - top).exp();
            sum += p;
            v += p * bin_centre(BIN_V, nv, i);
            w += p * bin_centre(BIN_OMEGA, nw, j);
        }
    }
    [v / sum, w / sum]
}

/// The command from the last layer's outputs: (v, ω) as they are, or decoded bins.
fn head_command(bins: [usize; 2], y: &[f32]) -> [f32; 2] {
    if is_categorical(bins) {
        decode_bins(bins, y)
    } else {
        [y[0], y[1]]
    }
}

fn relu_in_place(v: &mut [f32]) {
    for x in v {
        *x = x.max(0.0);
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
                    // The scan part only; the goal's columns are added per step.
                    for (o, ao) in a.iter_mut().enumerate() {
                        let row = &in1.w[o * in1.inputs..o * in1.inputs + scan.len()];
                        *ao += dot(row, scan);
                    }
                } else {
                    in1.accumulate(scan, &mut a);
                }
                Some(a)
            }
            FastNet::Mlp { .. } | FastNet::Patches { .. } => None,
        }
    }

    /// The RNN's command from the input projections of its L scans ([`FastNet::project`]).
    /// `goal` is the non-scan input: the goal, then the velocity where the net takes it.
    pub fn forward_projected(&self, proj: &[&[f32]], goal: &[f32]) -> [f32; 2] {
        head_command(self.bins(), &self.outputs_projected(proj, goal))
    }

    /// The RNN's last-layer outputs (what [`FastNet::forward_projected`] decodes) from the
    /// input projections of its L scans.
    pub fn outputs_projected(&self, proj: &[&[f32]], goal: &[f32]) -> Vec<f32> {
        let FastNet::Rnn {
            goal_in,
            in1,
            pool: _,
            bins: _,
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
                let n = in1.inputs - goal.len();
                for (o, ao) in a.iter_mut().enumerate() {
                    let row = &in1.w[o * in1.inputs + n..(o + 1) * in1.inputs];
                    *ao += dot(row, goal);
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
        h2.extend_from_slice(goal);
        let mut y = vec![0f32; out.outputs];
        out.apply(&h2, &mut y);
        y
    }

    /// The command of last-layer outputs ([`FastNet::outputs`]): (v, ω) as they are, or the
    /// categorical head's decoded bins.
    pub fn command(&self, y: &[f32]) -> [f32; 2] {
        head_command(self.bins(), y)
    }

    /// The categorical head's bins ([0, 0] for the regression).
    pub fn bins(&self) -> [usize; 2] {
        match self {
            FastNet::Rnn { bins, .. }
            | FastNet::Mlp { bins, .. }
            | FastNet::Patches { bins, .. } => *bins,
        }
    }

    /// Outputs of the last layer (2, K_v·K_ω, or K_v·K_ω·levels for a risk head).
    pub fn output_count(&self) -> usize {
        match self {
            FastNet::Rnn { out, .. } | FastNet::Mlp { out, .. } | FastNet::Patches { out, .. } => {
                out.outputs
            }
        }
    }

    /// Width of the non-scan input the network takes: 2 (the goal) or 4 (goal, then the
    /// robot's velocity).
    pub fn context(&self) -> usize {
        match self {
            FastNet::Rnn { out, .. } | FastNet::Patches { out, .. } => out.inputs - HIDDEN,
            FastNet::Mlp { context, .. } => *context,
        }
    }

    /// (v, ω) for one data point: `scans` are L scaled scans, oldest first; `goal` is the
    /// non-scan input ([`FastNet::context`] values: the goal, then the velocity).
    pub fn forward(&self, scans: &[&[f32]], goal: &[f32]) -> [f32; 2] {
        head_command(self.bins(), &self.outputs(scans, goal))
    }

    /// The last layer's outputs for one data point (what [`FastNet::forward`] decodes: the
    /// (v, ω) regression, the categorical head's logits, or the risk head's logits).
    pub fn outputs(&self, scans: &[&[f32]], goal: &[f32]) -> Vec<f32> {
        match self {
            FastNet::Rnn { .. } => {
                let proj: Vec<Vec<f32>> = scans
                    .iter()
                    .map(|x| self.project(x).expect("an RNN"))
                    .collect();
                let refs: Vec<&[f32]> = proj.iter().map(|p| p.as_slice()).collect();
                self.outputs_projected(&refs, goal)
            }
            FastNet::Patches { .. } => self.patches_outputs(scans, goal),
            FastNet::Mlp {
                l1,
                l2,
                out,
                pool,
                bins: _,
                ..
            } => {
                let mut x = pool_scan(scans.last().expect("one scan"), *pool).into_owned();
                x.extend_from_slice(goal);
                let mut a = vec![0f32; HIDDEN];
                l1.apply(&x, &mut a);
                leaky(&mut a);
                let mut b = vec![0f32; HIDDEN];
                l2.apply(&a, &mut b);
                leaky(&mut b);
                let mut y = vec![0f32; out.outputs];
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

#[cfg(test)]
mod tests {
    #[test]
    fn the_avx2_matvec_gives_the_portable_result_bit_for_bit() {
        let (rows, cols) = (37, 2883);
        let mut state = 1u32;
        let mut r = || {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 8) as f32 / 16_777_216.0 - 0.5
        };
        let w: Vec<f32> = (0..rows * cols).map(|_| r()).collect();
        let x: Vec<f32> = (0..cols).map(|_| r()).collect();
        let mut a = vec![0.1f32; rows];
        let mut b = a.clone();
        super::matvec(&w, &x, &mut a);
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU reports AVX2.
            unsafe { super::matvec_avx2::<4, 1>(&w, [&x], [&mut b]) };
        } else {
            super::matvec(&w, &x, &mut b);
        }
        #[cfg(not(target_arch = "x86_64"))]
        super::matvec(&w, &x, &mut b);
        assert_eq!(a, b);
        // Independent truth: the sums in f64.
        for (o, &got) in a.iter().enumerate() {
            let want: f64 = 0.1
                + (0..cols)
                    .map(|i| w[o * cols + i] as f64 * x[i] as f64)
                    .sum::<f64>();
            assert!((got as f64 - want).abs() < 1e-3, "row {o}: {got} vs {want}");
        }
    }

    /// The default network's shape (patch encoder, pool 8, a 5 × 9 head over 720 beams, L = 5)
    /// with seeded weights.
    fn patch_net(seed: u64) -> super::FastNet {
        use super::{Arch, Encoder, Method, PlannerNet};
        let arch = Arch {
            encoder: Encoder::Patches,
            pool: 8,
            bins: [5, 9],
            ..Arch::default()
        };
        PlannerNet::seeded_with(Method::DynaLflh, 720, arch, seed, &crate::Device::default()).fast()
    }

    #[test]
    fn multiply_adds_count_every_weight_as_often_as_it_is_applied() {
        let net = patch_net(0);
        // 90 patches of 5 scans × 16 beams → 32 → 32; head 90·32 + 2 → 256 → 256; out 258 → 45.
        let want = 90 * (80 * 32 + 32 * 32) + 2882 * 256 + 256 * 256 + 258 * 45;
        assert_eq!(net.multiply_adds(5, 720), want);
    }

    #[test]
    fn many_inputs_in_one_sweep_give_each_single_pass_bit_for_bit() {
        let mut state = 11u32;
        let mut r = || {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 8) as f32 / 16_777_216.0 - 0.5
        };
        // Sizes off the kernels' blocks (rows of 1, 2, 4; columns of 8).
        let d = super::Dense {
            inputs: 53,
            outputs: 11,
            w: (0..53 * 11).map(|_| r()).collect(),
            b: (0..11).map(|_| r()).collect(),
        };
        // Every batch size through 19: the four-, two- and one-input kernels and
        // their mixes.
        let xs: Vec<Vec<f32>> = (0..19).map(|_| (0..53).map(|_| r()).collect()).collect();
        for m in 0..=19 {
            let refs: Vec<&[f32]> = xs[..m].iter().map(Vec::as_slice).collect();
            let many = d.apply_many(&refs);
            assert_eq!(many.len(), m);
            for (x, got) in refs.iter().zip(&many) {
                let mut want = vec![0f32; 11];
                d.apply(x, &mut want);
                assert_eq!(got, &want, "batch of {m}");
            }
        }
    }

    #[test]
    fn two_inputs_in_one_sweep_give_each_single_pass_bit_for_bit() {
        let mut state = 7u32;
        let mut r = || {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 8) as f32 / 16_777_216.0
        };
        // A layer whose sizes are not multiples of four rows and eight columns.
        let d = super::Dense {
            inputs: 43,
            outputs: 7,
            w: (0..43 * 7).map(|_| r() - 0.5).collect(),
            b: (0..7).map(|_| r()).collect(),
        };
        let xa: Vec<f32> = (0..43).map(|_| r()).collect();
        let xb: Vec<f32> = (0..43).map(|_| r()).collect();
        let (mut ya, mut yb) = (vec![0f32; 7], vec![0f32; 7]);
        let (mut za, mut zb) = (vec![0f32; 7], vec![0f32; 7]);
        d.apply(&xa, &mut ya);
        d.apply(&xb, &mut yb);
        d.apply2([&xa, &xb], [&mut za, &mut zb]);
        assert_eq!((&ya, &yb), (&za, &zb));
        assert_ne!(ya, yb);
        // The whole patch encoder with a risk-sized head, as the mirror average runs it.
        let net = patch_net(3);
        let scans: Vec<Vec<f32>> = (0..5).map(|_| (0..720).map(|_| r()).collect()).collect();
        let mirrored: Vec<Vec<f32>> = scans
            .iter()
            .map(|s| s.iter().rev().copied().collect())
            .collect();
        let a: Vec<&[f32]> = scans.iter().map(Vec::as_slice).collect();
        let b: Vec<&[f32]> = mirrored.iter().map(Vec::as_slice).collect();
        let (ga, gb) = ([0.8f32, 0.6], [0.8f32, -0.6]);
        let [pa, pb] = net.outputs_pair((&a, &ga), (&b, &gb));
        let (sa, sb) = (net.outputs(&a, &ga), net.outputs(&b, &gb));
        assert_eq!(pa.len(), 45);
        assert_eq!((&pa, &pb), (&sa, &sb));
        assert_ne!(sa, sb);
    }
}
