//! The hallucination encoder: the LfLH conv stack and one autoregressive head per obstacle.
//!
//! Input: a plan window, 4 × 121 (x, y, vx, vy in the body frame at t = 0). Three Conv1d
//! layers without padding (4→16, k5, s2; 16→32, k5, s2; 32→64, k3, s2), each followed by a
//! leaky ReLU (slope 0.01), give 64 × 13 = 832 features. Head i, a single Linear layer, sees
//! the features and the *sampled* parameters of obstacles 0 … i−1 and outputs the mean and
//! log-variance of its obstacle's four parameters:
//! - Dyna-LfLH: (x0, y0, vx, vy) of a circle of fixed radius, centre x0 + vx·t;
//! - static LfLH: (location x, y, pre-softplus size a, b) of an axis-aligned ellipse.
//!
//! Samples are reparameterised (μ + ε·exp(½ logσ²), logσ² floored at log 1e-6) with ε drawn
//! from the caller's seeded generator, so a training run is reproducible.

use burn::module::Module;
use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::{leaky_relu, softplus};
use burn::tensor::{Device, Tensor, TensorData};
use lflh_core::plan::{ENCODER_CHANNELS, WINDOW_LEN};
use serde::{Deserialize, Serialize};

/// Which kind of obstacles the model hallucinates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Kind {
    /// Dyna-LfLH: moving circles of fixed radius.
    Dynamic,
    /// Static LfLH: ellipses of learned size that do not move.
    Static,
}

/// Parameters per obstacle in either kind.
pub const PARAMS: usize = 4;

/// Length of the encoder's feature vector for a 121-sample window.
pub fn feature_len() -> usize {
    let l1 = (WINDOW_LEN - 5) / 2 + 1;
    let l2 = (l1 - 5) / 2 + 1;
    let l3 = (l2 - 3) / 2 + 1;
    64 * l3
}

/// The encoder network.
#[derive(Module, Debug)]
pub struct Encoder {
    conv1: Conv1d,
    conv2: Conv1d,
    conv3: Conv1d,
    heads: Vec<Linear>,
}

/// One forward pass: per obstacle, the distribution and the sample.
pub struct Draw {
    /// Means, one [B, 4] tensor per obstacle.
    pub mean: Vec<Tensor<2>>,
    /// Log-variances (floored), one [B, 4] tensor per obstacle.
    pub logvar: Vec<Tensor<2>>,
    /// Sampled parameters in model space (before softplus for static sizes), [B, 4] each.
    pub raw: Vec<Tensor<2>>,
    /// Obstacle parameters as the decoder takes them: (x0, y0, vx, vy) or (x, y, a, b), [B, 4].
    pub params: Vec<Tensor<2>>,
}

impl Encoder {
    /// A freshly initialised encoder for `obstacles` heads (initialisation draws from the
    /// device's generator; seed it first for reproducibility).
    pub fn new(obstacles: usize, device: &Device) -> Self {
        let f = feature_len();
        Encoder {
            conv1: Conv1dConfig::new(ENCODER_CHANNELS, 16, 5)
                .with_stride(2)
                .init(device),
            conv2: Conv1dConfig::new(16, 32, 5).with_stride(2).init(device),
            conv3: Conv1dConfig::new(32, 64, 3).with_stride(2).init(device),
            heads: (0..obstacles)
                .map(|i| LinearConfig::new(f + PARAMS * i, 2 * PARAMS).init(device))
                .collect(),
        }
    }

    /// A freshly initialised encoder whose weights depend only on `seed`. The device's
    /// generator is process-wide, so seeding and initialisation happen under one lock:
    /// two models built at the same time on different threads still get their own seeds'
    /// weights.
    pub fn seeded(obstacles: usize, seed: u64, device: &Device) -> Self {
        let _guard = crate::INIT_LOCK.lock().unwrap_or_else(|e| e.into_inner());
        device.seed(seed);
        let enc = Encoder::new(obstacles, device);
        // burn draws a parameter's initial values lazily, on first use: use them all now,
        // while the generator is ours.
        let x = Tensor::<3>::zeros([1, ENCODER_CHANNELS, WINDOW_LEN], device);
        let _ = enc.draw(x, Kind::Dynamic, &vec![0.0; obstacles * PARAMS]);
        crate::ckpt::sequential_param_ids(enc)
    }

    /// Number of obstacle heads.
    pub fn obstacles(&self) -> usize {
        self.heads.len()
    }

    /// The 832 features of a batch of windows [B, 4, 121].
    pub fn features(&self, x: Tensor<3>) -> Tensor<2> {
        let x = leaky_relu(self.conv1.forward(x), 0.01);
        let x = leaky_relu(self.conv2.forward(x), 0.01);
        let x = leaky_relu(self.conv3.forward(x), 0.01);
        let [b, c, l] = x.dims();
        x.reshape([b, c * l])
    }

    /// Draws one obstacle set per window. `eps` holds B × obstacles × 4 standard normal
    /// values (row-major by window, then obstacle); pass zeros for the means.
    pub fn draw(&self, x: Tensor<3>, kind: Kind, eps: &[f32]) -> Draw {
        let device = x.device();
        let h = self.features(x);
        let b = h.dims()[0];
        let n = self.heads.len();
        assert_eq!(
            eps.len(),
            b * n * PARAMS,
            "one ε per window, obstacle and parameter"
        );
        let min_logvar = (1e-6f64).ln();
        let mut d = Draw {
            mean: vec![],
            logvar: vec![],
            raw: vec![],
            params: vec![],
        };
        let mut input = h;
        for (i, head) in self.heads.iter().enumerate() {
            let out = head.forward(input.clone());
            let mean = out.clone().slice([0..b, 0..PARAMS]);
            let logvar = out.slice([0..b, PARAMS..2 * PARAMS]).clamp_min(min_logvar);
            let e: Vec<f32> = (0..b)
                .flat_map(|w| (0..PARAMS).map(move |p| eps[(w * n + i) * PARAMS + p]))
                .collect();
            let e = Tensor::<2>::from_data(TensorData::new(e, [b, PARAMS]), &device);
            let raw = mean.clone() + e * logvar.clone().mul_scalar(0.5).exp();
            let params = match kind {
                Kind::Dynamic => raw.clone(),
                Kind::Static => {
                    let loc = raw.clone().slice([0..b, 0..2]);
                    let size = softplus(raw.clone().slice([0..b, 2..4]), 1.0);
                    Tensor::cat(vec![loc, size], 1)
                }
            };
            input = Tensor::cat(vec![input, raw.clone()], 1);
            d.mean.push(mean);
            d.logvar.push(logvar);
            d.raw.push(raw);
            d.params.push(params);
        }
        d
    }
}

/// A batch of encoder inputs as a tensor [B, 4, 121].
pub fn input_tensor(windows: &[Vec<f64>], device: &Device) -> Tensor<3> {
    let b = windows.len();
    let data: Vec<f32> = windows
        .iter()
        .flat_map(|w| w.iter().map(|&v| v as f32))
        .collect();
    Tensor::from_data(
        TensorData::new(data, [b, ENCODER_CHANNELS, WINDOW_LEN]),
        device,
    )
}

/// The values of a [B, 4] tensor as f64 rows.
pub fn rows(t: &Tensor<2>) -> Vec<[f64; PARAMS]> {
    let data = t.to_data();
    let v: Vec<f32> = data.try_to_vec::<f32>().expect("float tensor");
    v.chunks(PARAMS)
        .map(|c| [c[0] as f64, c[1] as f64, c[2] as f64, c[3] as f64])
        .collect()
}
