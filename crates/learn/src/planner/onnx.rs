//! ONNX export of a planner network, written directly as protobuf (opset 13).
//!
//! The graph takes raw ranges and does the input clipping and scaling itself:
//! inputs `scans` [N, L, beams] (metres) and `goal` [N, 2] (unit vector, robot frame; [N, 4]
//! for a network trained with the robot's velocity: the goal, then (v, ω) from odometry);
//! output `cmd` [N, 2] = (v, ω). The RNN is unrolled over its L scans. Only standard
//! operators are used (Slice, Reshape, Min, Mul, Gemm, Add, Relu, LeakyRelu, Concat), so any
//! ONNX runtime runs it (the patch encoder adds Pad and Transpose). Networks with the categorical head are not exported yet (their
//! decoding takes an arg-max and a neighbourhood mean): [`export`] says so.

use crate::planner::net::{Dense, FastNet, is_categorical};

/// A network the export cannot write.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The categorical head.
    #[error(
        "the network has a categorical head ({0} × {1} bins), which the ONNX export does not write yet; \
         deploy it with the project's own planner (eval, demo, the ROS node)"
    )]
    Categorical(usize, usize),
}

/// Protobuf wire encoding, just what ONNX needs.
#[derive(Default)]
struct Pb(Vec<u8>);

impl Pb {
    fn varint(&mut self, mut v: u64) {
        loop {
            let b = (v & 0x7f) as u8;
            v >>= 7;
            if v == 0 {
                self.0.push(b);
                break;
            }
            self.0.push(b | 0x80);
        }
    }
    fn key(&mut self, field: u32, wire: u8) {
        self.varint(((field as u64) << 3) | wire as u64);
    }
    fn int(&mut self, field: u32, v: u64) {
        self.key(field, 0);
        self.varint(v);
    }
    fn bytes(&mut self, field: u32, b: &[u8]) {
        self.key(field, 2);
        self.varint(b.len() as u64);
        self.0.extend_from_slice(b);
    }
    fn str(&mut self, field: u32, s: &str) {
        self.bytes(field, s.as_bytes());
    }
    fn msg(&mut self, field: u32, m: Pb) {
        self.bytes(field, &m.0);
    }
    fn float(&mut self, field: u32, f: f32) {
        self.key(field, 5);
        self.0.extend_from_slice(&f.to_le_bytes());
    }
}

const FLOAT: u64 = 1;
const INT64: u64 = 7;

struct Graph {
    nodes: Vec<Pb>,
    inits: Vec<Pb>,
    count: usize,
}

impl Graph {
    fn tensor_f32(&mut self, name: &str, dims: &[usize], data: &[f32]) {
        let mut t = Pb::default();
        for &d in dims {
            t.int(1, d as u64);
        }
        t.int(2, FLOAT);
        t.str(8, name);
        let raw: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        t.bytes(9, &raw);
        self.inits.push(t);
    }
    fn tensor_i64(&mut self, name: &str, data: &[i64]) {
        let mut t = Pb::default();
        t.int(1, data.len() as u64);
        t.int(2, INT64);
        t.str(8, name);
        let raw: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        t.bytes(9, &raw);
        self.inits.push(t);
    }
    /// Adds a node; returns its output's name.
    fn node(&mut self, op: &str, inputs: &[&str], attrs: Vec<Pb>) -> String {
        self.count += 1;
        let out = format!("{}_{}", op.to_lowercase(), self.count);
        let mut n = Pb::default();
        for i in inputs {
            n.str(1, i);
        }
        n.str(2, &out);
        n.str(3, &out);
        n.str(4, op);
        for a in attrs {
            n.msg(5, a);
        }
        self.nodes.push(n);
        out
    }
    fn dense(&mut self, name: &str, d: &Dense, x: &str) -> String {
        let w = format!("{name}.weight");
        let b = format!("{name}.bias");
        // Gemm with transB = 1 takes W as stored: outputs × inputs.
        self.tensor_f32(&w, &[d.outputs, d.inputs], &d.w);
        self.tensor_f32(&b, &[d.outputs], &d.b);
        self.node("Gemm", &[x, &w, &b], vec![attr_int("transB", 1)])
    }
}

fn attr_int(name: &str, v: i64) -> Pb {
    let mut a = Pb::default();
    a.str(1, name);
    a.int(3, v as u64);
    a.int(20, 2);
    a
}

fn attr_ints(name: &str, v: &[i64]) -> Pb {
    let mut a = Pb::default();
    a.str(1, name);
    for &x in v {
        a.int(8, x as u64);
    }
    a.int(20, 7);
    a
}

fn attr_float(name: &str, v: f32) -> Pb {
    let mut a = Pb::default();
    a.str(1, name);
    a.float(2, v);
    a.int(20, 1);
    a
}

fn value_info(name: &str, dims: &[Option<usize>]) -> Pb {
    let mut shape = Pb::default();
    for d in dims {
        let mut dim = Pb::default();
        match d {
            Some(v) => dim.int(1, *v as u64),
            None => dim.str(2, "N"),
        }
        shape.msg(1, dim);
    }
    let mut tt = Pb::default();
    tt.int(1, FLOAT);
    tt.msg(2, shape);
    let mut ty = Pb::default();
    ty.msg(1, tt);
    let mut v = Pb::default();
    v.str(1, name);
    v.msg(2, ty);
    v
}

/// The ONNX model bytes of `net` for `history` scans of `beams` beams clipped at `clip`.
pub fn export(
    net: &FastNet,
    history: usize,
    beams: usize,
    clip: f32,
) -> Result<Vec<u8>, ExportError> {
    let bins = net.bins();
    if is_categorical(bins) {
        return Err(ExportError::Categorical(bins[0], bins[1]));
    }
    Ok(graph(net, history, beams, clip, "cmd"))
}

/// The ONNX model bytes of a risk head ([`crate::planner::data::DatasetConfig::risk_bins`]):
/// the same inputs, output `risk_logits` [N, K_v·K_ω] (v-major; σ of a logit is the predicted
/// probability that the grid's constant command collides within the horizon). The command
/// is chosen from them outside the graph, by
/// [`crate::planner::deploy::risk_command`].
pub fn export_risk(net: &FastNet, history: usize, beams: usize, clip: f32) -> Vec<u8> {
    graph(net, history, beams, clip, "risk_logits")
}

fn graph(net: &FastNet, history: usize, beams: usize, clip: f32, output: &str) -> Vec<u8> {
    let mut g = Graph {
        nodes: Vec::new(),
        inits: Vec::new(),
        count: 0,
    };
    let (pool, min_pool) = match net {
        FastNet::Rnn { pool, .. } | FastNet::Mlp { pool, .. } => ((*pool).max(1), true),
        FastNet::Patches { pool, .. } => ((*pool).max(1), false),
    };
    let cells = beams / pool;
    let scaled = scaled_scans(&mut g, clip, pool, cells, min_pool);
    let out = match net {
        FastNet::Rnn {
            goal_in,
            in1,
            rec1,
            in2,
            rec2,
            out,
            ..
        } => {
            let layers = [in1, rec1, in2, rec2, out];
            rnn(&mut g, &scaled, history, *goal_in, layers)
        }
        FastNet::Mlp { l1, l2, out, .. } => {
            let x = scan_at(&mut g, &scaled, history - 1);
            let z = g.node("Concat", &[&x, "goal"], vec![attr_int("axis", 1)]);
            let a = g.dense("l1", l1, &z);
            let a = g.node("LeakyRelu", &[&a], vec![attr_float("alpha", 0.01)]);
            let b = g.dense("l2", l2, &a);
            let b = g.node("LeakyRelu", &[&b], vec![attr_float("alpha", 0.01)]);
            g.dense("out", out, &b)
        }
        FastNet::Patches {
            p1,
            p2,
            h1,
            h2,
            out,
            ..
        } => patches(&mut g, &scaled, history, pool, cells, [p1, p2, h1, h2, out]),
    };
    model_bytes(g, &out, output, history, beams, net)
}

/// The scans clipped and scaled to [0, 1] (`scans` [N, L, beams]), min-pooled in sectors
/// of `pool` beams when `min_pool`; adds the constants the later nodes share (`flat`,
/// `axis1`).
fn scaled_scans(g: &mut Graph, clip: f32, pool: usize, cells: usize, min_pool: bool) -> String {
    g.tensor_f32("clip", &[], &[clip]);
    g.tensor_f32("inv_clip", &[], &[1.0 / clip]);
    g.tensor_i64("axis1", &[1]);
    g.tensor_i64("flat", &[-1, cells as i64]);
    let clipped = g.node("Min", &["scans", "clip"], vec![]);
    let mut scaled = g.node("Mul", &[&clipped, "inv_clip"], vec![]);
    if pool > 1 && min_pool {
        // Min-pool sectors of `pool` beams: [N, L, beams] → [N, L, cells, pool] → min.
        g.tensor_i64("sectors", &[0, 0, cells as i64, pool as i64]);
        let r = g.node("Reshape", &[&scaled, "sectors"], vec![]);
        scaled = g.node(
            "ReduceMin",
            &[&r],
            vec![attr_ints("axes", &[3]), attr_int("keepdims", 0)],
        );
    }
    scaled
}

/// Scan `t` of the scaled history as [N, cells].
fn scan_at(g: &mut Graph, scaled: &str, t: usize) -> String {
    let s = format!("t{t}");
    let e = format!("t{}", t + 1);
    g.tensor_i64(&s, &[t as i64]);
    g.tensor_i64(&e, &[t as i64 + 1]);
    let sl = g.node("Slice", &[scaled, &s, &e, "axis1"], vec![]);
    g.node("Reshape", &[&sl, "flat"], vec![])
}

/// The two-layer ReLU RNN unrolled over the history (`layers`: in1, rec1, in2, rec2, out),
/// then its head on the last state and the goal.
fn rnn(g: &mut Graph, scaled: &str, history: usize, goal_in: bool, layers: [&Dense; 5]) -> String {
    let [in1, rec1, in2, rec2, out] = layers;
    let mut h1: Option<String> = None;
    let mut h2: Option<String> = None;
    for t in 0..history {
        let mut x = scan_at(g, scaled, t);
        if goal_in {
            x = g.node("Concat", &[&x, "goal"], vec![attr_int("axis", 1)]);
        }
        // The same initializers serve every step (named once).
        let mut a = if t == 0 {
            g.dense("in1", in1, &x)
        } else {
            gemm_shared(g, "in1", &x)
        };
        if let Some(h) = &h1 {
            let r = if t == 1 {
                g.dense("rec1", rec1, h)
            } else {
                gemm_shared(g, "rec1", h)
            };
            a = g.node("Add", &[&a, &r], vec![]);
        }
        let n1 = g.node("Relu", &[&a], vec![]);
        let mut b = if t == 0 {
            g.dense("in2", in2, &n1)
        } else {
            gemm_shared(g, "in2", &n1)
        };
        if let Some(h) = &h2 {
            let r = if t == 1 {
                g.dense("rec2", rec2, h)
            } else {
                gemm_shared(g, "rec2", h)
            };
            b = g.node("Add", &[&b, &r], vec![]);
        }
        let n2 = g.node("Relu", &[&b], vec![]);
        h1 = Some(n1);
        h2 = Some(n2);
    }
    let h = h2.expect("at least one scan");
    let lr = g.node("LeakyRelu", &[&h], vec![attr_float("alpha", 0.01)]);
    let z = g.node("Concat", &[&lr, "goal"], vec![attr_int("axis", 1)]);
    g.dense("out", out, &z)
}

/// The patch encoder (`layers`: p1, p2 per patch; h1, h2, out on the features and goal).
fn patches(
    g: &mut Graph,
    scaled: &str,
    history: usize,
    pool: usize,
    cells: usize,
    layers: [&Dense; 5],
) -> String {
    let [p1, p2, h1, h2, out] = layers;
    // Patch c: beams [c·s, c·s + 2s) of every scan, the clip (1 after scaling) past the last
    // beam; [N, L, beams] → [N·cells, L·2s], as the Rust network builds it.
    let s = pool as i64;
    let c = cells as i64;
    g.tensor_i64("patch_cells", &[0, 0, c, s]);
    let r = g.node("Reshape", &[scaled, "patch_cells"], vec![]);
    g.tensor_i64("patch_pads", &[0, 0, 0, 0, 0, 0, 1, 0]);
    g.tensor_f32("one", &[], &[1.0]);
    let padded = g.node("Pad", &[&r, "patch_pads", "one"], vec![]);
    g.tensor_i64("patch_from", &[1]);
    g.tensor_i64("patch_to", &[c + 1]);
    g.tensor_i64("axis2", &[2]);
    let next = g.node(
        "Slice",
        &[&padded, "patch_from", "patch_to", "axis2"],
        vec![],
    );
    let p = g.node("Concat", &[&r, &next], vec![attr_int("axis", 3)]);
    let p = g.node("Transpose", &[&p], vec![attr_ints("perm", &[0, 2, 1, 3])]);
    g.tensor_i64("patch_rows", &[-1, history as i64 * 2 * s]);
    let x = g.node("Reshape", &[&p, "patch_rows"], vec![]);
    let a = g.dense("p1", p1, &x);
    let a = g.node("Relu", &[&a], vec![]);
    let f = g.dense("p2", p2, &a);
    let f = g.node("Relu", &[&f], vec![]);
    g.tensor_i64("patch_features", &[-1, c * p2.outputs as i64]);
    let f = g.node("Reshape", &[&f, "patch_features"], vec![]);
    let z = g.node("Concat", &[&f, "goal"], vec![attr_int("axis", 1)]);
    let z = g.dense("h1", h1, &z);
    let z = g.node("Relu", &[&z], vec![]);
    let z = g.dense("h2", h2, &z);
    let z = g.node("Relu", &[&z], vec![]);
    let z = g.node("Concat", &[&z, "goal"], vec![attr_int("axis", 1)]);
    g.dense("out", out, &z)
}

/// The model's bytes: the graph with `out` named `output`, its inputs' and output's shapes,
/// opset 13.
fn model_bytes(
    mut g: Graph,
    out: &str,
    output: &str,
    history: usize,
    beams: usize,
    net: &FastNet,
) -> Vec<u8> {
    let mut id = Pb::default();
    id.str(1, out);
    id.str(2, output);
    id.str(3, "output");
    id.str(4, "Identity");
    g.nodes.push(id);

    let mut graph = Pb::default();
    for n in g.nodes {
        graph.msg(1, n);
    }
    graph.str(2, "dyna_lflh_planner");
    for t in g.inits {
        graph.msg(5, t);
    }
    graph.msg(11, value_info("scans", &[None, Some(history), Some(beams)]));
    graph.msg(11, value_info("goal", &[None, Some(net.context())]));
    graph.msg(12, value_info(output, &[None, Some(net.output_count())]));
    let mut opset = Pb::default();
    opset.str(1, "");
    opset.int(2, 13);
    let mut model = Pb::default();
    model.int(1, 8);
    model.str(2, "dyna-lflh");
    model.str(3, env!("CARGO_PKG_VERSION"));
    model.msg(7, graph);
    model.msg(8, opset);
    model.0
}

/// A Gemm on initializers already added under `name`.
fn gemm_shared(g: &mut Graph, name: &str, x: &str) -> String {
    let w = format!("{name}.weight");
    let b = format!("{name}.bias");
    g.node("Gemm", &[x, &w, &b], vec![attr_int("transB", 1)])
}
