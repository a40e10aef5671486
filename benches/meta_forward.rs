//! Batched meta-policy throughput, one thread, against PyTorch: the
//! randomly initialised thesis selector (3 -> 16 tanh -> 4) over the four
//! Pendulum-v1 candidate shapes `[]`, `[64]`, `[64, 64]`, `[64, 64, 64]` (the
//! setting of `benches/rollout.rs`), on batches of 1 to 4096 observations.
//!
//! One meta-step on a batch of `B` observations: the selector's
//! [`Mlp::forward_batch`], argmax per row, then for each candidate the rows
//! that chose it gathered into a contiguous buffer, its `forward_batch` (one
//! [`BatchBuf`] per network, sized up front: nothing is allocated in the
//! timed loop) and the actions scattered back; then the observations are
//! updated, `obs = cos(2 acos(obs) + action / 2)` per entry (in `f64` here,
//! `f32` in the peer): the Chebyshev map `2x^2 - 1`, chaotic on `[-1, 1]`,
//! turned by the action, which keeps every candidate in use in the same mix
//! at every batch size (the peer's docstring has more). Prints one
//! JSON line per batch size, `{"impl": "caaps", "batch", "rows_per_s",
//! "usage", "gflop_per_s"}`, the GFLOP/s counting the thesis FLOPs of the
//! rows actually routed (the selector's per row plus the chosen candidate's
//! [`Mlp::flops`]), to read against a roofline.
//!
//! `cargo bench --bench meta_forward [-- [--seconds S] [--peer PYTHON] [BATCH ...]]`
//! (default batches 1 4 16 64 256 1024 4096, 0.5 s each). With `--peer`,
//! it then runs the PyTorch peer `scripts/peers/torch_meta_peer.py` with that
//! interpreter (`scripts/setup-peers.sh --torch` makes one) on the same
//! networks (written to a JSON file for it), batch sizes and seconds, and
//! prints a table of both and the ratio caaps / torch.

use std::fmt::Write as _;
use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use caaps::core::rng::rng;
use caaps::core::{Activation, BatchBuf, ForwardBuf, Head, Mlp, MlpSelector};
use serde_json::{Value, json};

const DIM: usize = 3;
const DEFAULT_BATCHES: [usize; 7] = [1, 4, 16, 64, 256, 1024, 4096];

/// The four candidates and the selector of `benches/rollout.rs`.
fn networks() -> (Mlp, Vec<Mlp>) {
    let shapes: [&[usize]; 4] = [&[], &[64], &[64, 64], &[64, 64, 64]];
    let mut r = rng(0);
    let cands = shapes
        .iter()
        .map(|h| {
            let mut m = Mlp::new(DIM, h, 1, Activation::Tanh, Head::Gaussian);
            m.init_normal(&mut r);
            m
        })
        .collect();
    let mut sel = MlpSelector::thesis(DIM, 4).net().clone();
    sel.init_normal(&mut rng(1));
    (sel, cands)
}

/// The networks as the peer reads them: per layer `[weight[out][in], bias]`.
fn networks_json(sel: &Mlp, cands: &[Mlp]) -> Value {
    let layers = |m: &Mlp| -> Value {
        m.layers()
            .iter()
            .map(|l| {
                let w: Vec<Vec<f32>> = (0..l.fan_out)
                    .map(|o| (0..l.fan_in).map(|i| l.weight(o, i)).collect())
                    .collect();
                json!([w, l.b])
            })
            .collect()
    };
    json!({
        "selector": layers(sel),
        "candidates": cands.iter().map(layers).collect::<Vec<_>>(),
    })
}

/// Everything one meta-step touches, sized for `batch` rows up front.
struct Meta {
    sel: Mlp,
    cands: Vec<Mlp>,
    sel_buf: BatchBuf,
    bufs: Vec<BatchBuf>,
    scores: Vec<f32>,
    /// Rows that chose each candidate, in row order.
    rows: Vec<Vec<usize>>,
    gathered: Vec<f64>,
    out: Vec<f32>,
    action: Vec<f32>,
    /// Rows routed to each candidate since the last reset.
    counts: Vec<u64>,
}

impl Meta {
    fn new(sel: &Mlp, cands: &[Mlp], batch: usize) -> Self {
        let k = cands.len();
        Meta {
            sel_buf: BatchBuf::for_mlp(sel, batch),
            bufs: cands.iter().map(|c| BatchBuf::for_mlp(c, batch)).collect(),
            scores: vec![0.0; batch * k],
            rows: (0..k).map(|_| Vec::with_capacity(batch)).collect(),
            gathered: vec![0.0; batch * DIM],
            out: vec![0.0; batch],
            action: vec![0.0; batch],
            counts: vec![0; k],
            sel: sel.clone(),
            cands: cands.to_vec(),
        }
    }

    fn step(&mut self, obs: &mut [f64]) {
        let (batch, k) = (obs.len() / DIM, self.cands.len());
        let scores = &mut self.scores[..batch * k];
        self.sel.forward_batch(obs, &mut self.sel_buf, scores);
        self.rows.iter_mut().for_each(Vec::clear);
        for (r, s) in scores.chunks_exact(k).enumerate() {
            self.rows[caaps::core::math::argmax(s)].push(r);
        }
        for (c, rows) in self.rows.iter().enumerate() {
            let n = rows.len();
            if n == 0 {
                continue;
            }
            self.counts[c] += n as u64;
            let x = &mut self.gathered[..n * DIM];
            for (dst, &r) in x.chunks_exact_mut(DIM).zip(rows) {
                dst.copy_from_slice(&obs[r * DIM..(r + 1) * DIM]);
            }
            let y = &mut self.out[..n];
            self.cands[c].forward_batch(x, &mut self.bufs[c], y);
            for (&r, &a) in rows.iter().zip(y.iter()) {
                self.action[r] = a;
            }
        }
        // cos(2 acos x + a / 2), the peer's update, without an acos and a cos
        // per entry: with x = cos t, cos 2t = 2x^2 - 1 and sin 2t =
        // 2x sqrt(1 - x^2). Five times faster than the libm calls (17 against
        // 113 ns a row); clamped so that rounding cannot leave [-1, 1].
        for (o, &a) in obs.chunks_exact_mut(DIM).zip(&self.action[..batch]) {
            let (s, c) = (0.5 * a as f64).sin_cos();
            for v in o {
                let x = *v;
                let sin2t = 2.0 * x * (1.0 - x * x).max(0.0).sqrt();
                *v = ((2.0 * x * x - 1.0) * c - sin2t * s).clamp(-1.0, 1.0);
            }
        }
    }
}

/// One meta-step of 37 rows against the row-at-a-time [`Mlp::forward`] of the
/// selector and the chosen candidate: the same actions, to the bit.
fn check_step(sel: &Mlp, cands: &[Mlp]) {
    let mut obs = initial_obs(37);
    let mut meta = Meta::new(sel, cands, 37);
    let before = obs.clone();
    meta.step(&mut obs);
    let (mut buf, mut scores, mut a) = (ForwardBuf::default(), [0.0f32; 4], [0.0f32]);
    for (r, o) in before.chunks_exact(DIM).enumerate() {
        sel.forward(o, &mut buf, &mut scores);
        cands[caaps::core::math::argmax(&scores)].forward(o, &mut buf, &mut a);
        assert_eq!(a[0].to_bits(), meta.action[r].to_bits(), "row {r}");
    }
}

/// First observations, row `r`: `[cos 0.1r, sin 0.1r, sin 0.07r]` (the peer's).
fn initial_obs(batch: usize) -> Vec<f64> {
    (0..batch)
        .flat_map(|r| {
            let t = 0.1 * r as f64;
            [t.cos(), t.sin(), (0.7 * t).sin()]
        })
        .collect()
}

struct Measured {
    batch: usize,
    rows_per_s: f64,
    usage: Vec<f64>,
    gflop_per_s: f64,
}

fn run(sel: &Mlp, cands: &[Mlp], batch: usize, seconds: f64) -> Measured {
    let mut meta = Meta::new(sel, cands, batch);
    let mut obs = initial_obs(batch);
    let t0 = Instant::now();
    while t0.elapsed().as_secs_f64() < 0.2 * seconds {
        meta.step(&mut obs); // warm-up
    }
    meta.counts.iter_mut().for_each(|c| *c = 0);
    let (mut steps, t0) = (0u64, Instant::now());
    let dt = loop {
        meta.step(&mut obs);
        steps += 1;
        let dt = t0.elapsed();
        if dt >= Duration::from_secs_f64(seconds) {
            break dt.as_secs_f64();
        }
    };
    black_box(&obs);
    let rows = (steps * batch as u64) as f64;
    // The selector's FLOPs are its network's (`Selector::flops` of `MlpSelector`).
    let flops: f64 = rows * sel.flops() as f64
        + meta
            .counts
            .iter()
            .zip(cands)
            .map(|(&n, c)| n as f64 * c.flops() as f64)
            .sum::<f64>();
    Measured {
        batch,
        rows_per_s: rows / dt,
        usage: meta.counts.iter().map(|&n| n as f64 / rows).collect(),
        gflop_per_s: flops / dt / 1e9,
    }
}

/// Runs the PyTorch peer and parses its JSON lines.
fn run_peer(python: &str, weights: &Path, batches: &[usize], seconds: f64) -> Vec<Value> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/peers/torch_meta_peer.py");
    let out = Command::new(python)
        .arg(&script)
        .arg("--seconds")
        .arg(seconds.to_string())
        .arg("--weights")
        .arg(weights)
        .args(batches.iter().map(usize::to_string))
        .output()
        .unwrap_or_else(|e| panic!("cannot run {python} {}: {e}", script.display()));
    assert!(
        out.status.success(),
        "the peer failed ({}):\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| {
            println!("{l}");
            serde_json::from_str(l).expect("the peer prints JSON lines")
        })
        .collect();
    assert_eq!(lines.len(), batches.len(), "one peer line per batch size");
    lines
}

/// The number of threads of this process (Linux), to show that it ran on one.
fn threads() -> Option<usize> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("Threads:"))?;
    line["Threads:".len()..].trim().parse().ok()
}

fn fmt_usage(u: &[f64]) -> String {
    u.iter().fold(String::new(), |mut s, f| {
        let _ = write!(s, "{}{:.2}", if s.is_empty() { "" } else { "/" }, f);
        s
    })
}

fn main() {
    let (mut peer, mut seconds, mut batches) = (None, 0.5, Vec::new());
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--bench" => {} // cargo's
            "--peer" => peer = Some(args.next().expect("--peer PYTHON")),
            "--seconds" => {
                seconds = args
                    .next()
                    .and_then(|s| s.parse().ok())
                    .expect("--seconds S")
            }
            b => batches.push(b.parse::<usize>().unwrap_or_else(|_| {
                panic!("unknown argument {b:?} (--peer PYTHON, --seconds S, batch sizes)")
            })),
        }
    }
    if batches.is_empty() {
        batches = DEFAULT_BATCHES.to_vec();
    }
    assert!(batches.iter().all(|&b| b > 0), "batch sizes are positive");

    let (sel, cands) = networks();
    check_step(&sel, &cands);
    let ours: Vec<Measured> = batches
        .iter()
        .map(|&b| {
            let m = run(&sel, &cands, b, seconds);
            let line = json!({"impl": "caaps", "batch": b, "rows_per_s": m.rows_per_s,
                "usage": m.usage, "gflop_per_s": m.gflop_per_s});
            println!("{line}");
            m
        })
        .collect();
    if let Some(n) = threads() {
        println!("caaps ran with {n} thread(s) in the process");
    }

    let theirs = peer.map(|python| {
        let path = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("meta_forward_networks.json");
        std::fs::write(&path, networks_json(&sel, &cands).to_string()).expect("write networks");
        run_peer(&python, &path, &batches, seconds)
    });

    let sel_flops = sel.flops() as f64;
    let flops_per_row = |u: &[f64]| -> f64 {
        sel_flops
            + u.iter()
                .zip(&cands)
                .map(|(f, c)| f * c.flops() as f64)
                .sum::<f64>()
    };
    println!();
    println!(
        "{:>6} {:>14} {:>14} {:>7} {:>8} {:>8}  {:<19} {:<19}",
        "batch",
        "caaps rows/s",
        "torch rows/s",
        "ratio",
        "caaps",
        "torch",
        "caaps usage",
        "torch usage"
    );
    println!(
        "{:>6} {:>14} {:>14} {:>7} {:>8} {:>8}",
        "", "", "", "", "GFLOP/s", "GFLOP/s"
    );
    for (k, m) in ours.iter().enumerate() {
        let t = theirs.as_ref().map(|v| &v[k]);
        let t_rows = t.and_then(|v| v["rows_per_s"].as_f64());
        let t_usage: Option<Vec<f64>> = t.and_then(|v| {
            v["usage"]
                .as_array()
                .map(|a| a.iter().filter_map(Value::as_f64).collect())
        });
        let dash = || "-".to_string();
        println!(
            "{:>6} {:>14.0} {:>14} {:>7} {:>8.2} {:>8}  {:<19} {:<19}",
            m.batch,
            m.rows_per_s,
            t_rows.map_or_else(dash, |r| format!("{r:.0}")),
            t_rows.map_or_else(dash, |r| format!("{:.2}", m.rows_per_s / r)),
            m.gflop_per_s,
            t_rows
                .zip(t_usage.as_ref())
                .map_or_else(dash, |(r, u)| format!("{:.2}", r * flops_per_row(u) / 1e9)),
            fmt_usage(&m.usage),
            t_usage.as_deref().map_or_else(dash, fmt_usage),
        );
    }
}
