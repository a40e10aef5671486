//! Multi-layer perceptrons: the candidate policies and the building block of
//! selectors.
//!
//! An [`Mlp`] is `input -> [Linear -> activation] x hidden -> Linear`, with an
//! optional [`RunningNorm`] in front and a [`Head`] that says how the output
//! becomes an action. Weights are `f32` (as in PyTorch) and stored
//! input-major (`w[i * fan_out + o]`), so the forward pass is a sequence of
//! vectorised axpys; model files use PyTorch's `[out, in]` layout and are
//! transposed on load. [`Mlp::forward_batch`] runs a whole batch of
//! observations at once (each layer one [`dense_batch`]), bit-identical to
//! [`Mlp::forward`] row by row.
//!
//! FLOPs of one forward pass follow the thesis
//! (`docs/THESIS.md#candidates-and-their-cost`): `2 x sum fan_in x fan_out`
//! over the weight matrices; biases, activations and normalisation are not
//! counted.

use rand::RngExt;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::error::{CoreError, Result};
use crate::math::{argmax, dense, dense_batch};
use crate::normalizer::RunningNorm;
use crate::rng::Rng;

/// Hidden-layer activation.
///
/// # Examples
///
/// ```
/// use caaps_core::Activation;
/// let mut x = [-2.0f32, 0.0, 0.5];
/// Activation::Relu.apply(&mut x);
/// assert_eq!(x, [0.0, 0.0, 0.5]);
/// Activation::Tanh.apply(&mut x);
/// assert!((x[2] - 0.5f32.tanh()).abs() < 1e-6);
/// assert_eq!(Activation::default().as_str(), "tanh");
/// assert_eq!(serde_json::to_string(&Activation::Relu).unwrap(), r#""relu""#);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// Hyperbolic tangent (the thesis' choice).
    #[default]
    Tanh,
    /// Rectified linear unit, for imported PyTorch policies.
    Relu,
}

impl Activation {
    /// Applies the activation in place.
    #[inline]
    pub fn apply(self, x: &mut [f32]) {
        match self {
            Activation::Tanh => crate::math::tanh_inplace(x),
            Activation::Relu => x.iter_mut().for_each(|v| *v = v.max(0.0)),
        }
    }

    /// Name used in model files.
    pub fn as_str(self) -> &'static str {
        match self {
            Activation::Tanh => "tanh",
            Activation::Relu => "relu",
        }
    }
}

/// How the network output becomes an action.
///
/// # Examples
///
/// ```
/// use caaps_core::{Activation, ForwardBuf, Head, Mlp};
/// let mut net = Mlp::new(2, &[], 3, Activation::Tanh, Head::Categorical);
/// net.layers_mut()[0].b = vec![0.1, 0.7, 0.2]; // the logits, with zero weights
/// let (mut logits, mut action) = ([0.0f32; 3], [0.0]);
/// net.act_with(&[0.0, 0.0], &mut ForwardBuf::default(), &mut logits, &mut action);
/// assert_eq!(action, [1.0]); // the argmax, as a discrete action
/// assert_eq!(net.action_dim(), 1);
/// assert_eq!(Head::Categorical.as_str(), "categorical");
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Head {
    /// Diagonal Gaussian with state-independent log standard deviation; the
    /// output is the mean, which is the action at evaluation.
    Gaussian,
    /// Categorical over `out_dim` choices; the output is the logits and the
    /// action at evaluation is their argmax.
    Categorical,
    /// Raw outputs, no distribution (selector scores, value functions).
    Linear,
}

impl Head {
    /// Name used in model files.
    pub fn as_str(self) -> &'static str {
        match self {
            Head::Gaussian => "gaussian",
            Head::Categorical => "categorical",
            Head::Linear => "linear",
        }
    }
}

/// One dense layer, weights input-major.
///
/// # Examples
///
/// ```
/// use caaps_core::Layer;
/// let mut l = Layer::zeros(3, 2); // 3 inputs, 2 outputs
/// assert_eq!(l.num_params(), 3 * 2 + 2);
/// l.w[1 * 2 + 0] = 0.5; // input 1 -> output 0, stored input-major
/// assert_eq!(l.weight(0, 1), 0.5); // read as PyTorch's `weight[out, in]`
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Layer {
    /// Input width.
    pub fan_in: usize,
    /// Output width.
    pub fan_out: usize,
    /// Weights, `w[i * fan_out + o]`.
    pub w: Vec<f32>,
    /// Biases, `fan_out` long.
    pub b: Vec<f32>,
}

impl Layer {
    /// A zero layer.
    pub fn zeros(fan_in: usize, fan_out: usize) -> Self {
        Layer {
            fan_in,
            fan_out,
            w: vec![0.0; fan_in * fan_out],
            b: vec![0.0; fan_out],
        }
    }

    /// Weight `(out, in)` in PyTorch's indexing.
    ///
    /// # Panics
    ///
    /// If `i * fan_out + o` is past the end of `w` (`i >= fan_in`, for
    /// instance); `o` is not checked against `fan_out`.
    #[inline]
    pub fn weight(&self, o: usize, i: usize) -> f32 {
        self.w[i * self.fan_out + o]
    }

    /// Number of parameters (weights and biases).
    pub fn num_params(&self) -> usize {
        self.w.len() + self.b.len()
    }
}

/// Scratch buffers for [`Mlp::forward`], sized for one network.
///
/// # Examples
///
/// ```
/// use caaps_core::{Activation, ForwardBuf, Head, Mlp};
/// let net = Mlp::new(2, &[16, 16], 1, Activation::Tanh, Head::Linear);
/// // Sized up front; `ForwardBuf::default()` grows on first use instead.
/// let mut buf = ForwardBuf::for_mlp(&net);
/// let mut out = [1.0f32];
/// for obs in [[0.0, 1.0], [2.0, -3.0]] {
///     net.forward(&obs, &mut buf, &mut out); // no allocation
///     assert_eq!(out, [0.0]); // zero weights
/// }
/// ```
#[derive(Clone, Debug, Default)]
pub struct ForwardBuf {
    input: Vec<f32>,
    a: Vec<f32>,
    b: Vec<f32>,
}

impl ForwardBuf {
    /// Buffers large enough for `mlp`.
    pub fn for_mlp(mlp: &Mlp) -> Self {
        let w = mlp.max_width();
        ForwardBuf {
            input: vec![0.0; mlp.obs_dim()],
            a: vec![0.0; w],
            b: vec![0.0; w],
        }
    }

    fn ensure_hidden(&mut self, mlp: &Mlp) {
        let w = mlp.max_width();
        if self.a.len() < w {
            self.a.resize(w, 0.0);
            self.b.resize(w, 0.0);
        }
    }

    fn ensure(&mut self, mlp: &Mlp) {
        self.ensure_hidden(mlp);
        if self.input.len() < mlp.obs_dim() {
            self.input.resize(mlp.obs_dim(), 0.0);
        }
    }
}

/// Scratch buffers for [`Mlp::forward_batch`]: the normalised inputs and
/// two hidden activations, each a whole batch wide. Reused across calls, they
/// grow to the largest batch seen and never shrink.
///
/// # Examples
///
/// ```
/// use caaps_core::{Activation, BatchBuf, ForwardBuf, Head, Mlp, rng::rng};
/// let mut net = Mlp::new(3, &[64, 64], 1, Activation::Tanh, Head::Gaussian);
/// net.init_normal(&mut rng(0));
/// // Room for 256 rows up front; `BatchBuf::default()` grows on first use instead.
/// let mut buf = BatchBuf::for_mlp(&net, 256);
/// let obs: Vec<f64> = (0..256 * 3).map(|k| (k as f64 * 0.1).sin()).collect();
/// let mut out = vec![0.0f32; 256]; // one output per row
/// net.forward_batch(&obs, &mut buf, &mut out); // no allocation
/// let mut one = [0.0f32];
/// net.forward(&obs[3 * 17..3 * 18], &mut ForwardBuf::default(), &mut one);
/// assert_eq!(out[17].to_bits(), one[0].to_bits()); // row 17, to the bit
/// ```
#[derive(Clone, Debug, Default)]
pub struct BatchBuf {
    input: Vec<f32>,
    a: Vec<f32>,
    b: Vec<f32>,
}

impl BatchBuf {
    /// Buffers large enough for `batch` rows of `mlp`.
    pub fn for_mlp(mlp: &Mlp, batch: usize) -> Self {
        let w = mlp.max_width() * batch;
        BatchBuf {
            input: vec![0.0; mlp.obs_dim() * batch],
            a: vec![0.0; w],
            b: vec![0.0; w],
        }
    }

    fn ensure_hidden(&mut self, mlp: &Mlp, batch: usize) {
        let w = mlp.max_width() * batch;
        if self.a.len() < w {
            self.a.resize(w, 0.0);
            self.b.resize(w, 0.0);
        }
    }
}

/// A multi-layer perceptron policy or network.
///
/// Deserialising one (a checkpoint's state) checks it as
/// [`Mlp::from_layers`] does, and that the stored sizes agree with the
/// layers, so a corrupt or edited checkpoint is an error rather than a
/// network whose forward pass would index out of bounds.
///
/// # Examples
///
/// ```
/// use caaps_core::{Activation, ForwardBuf, Head, Mlp, rng::rng};
/// let mut pi = Mlp::new(3, &[64, 64], 1, Activation::Tanh, Head::Gaussian);
/// assert_eq!(pi.flops(), 2 * (3 * 64 + 64 * 64 + 64 * 1));
/// assert_eq!(pi.num_params(), (3 * 64 + 64) + (64 * 64 + 64) + (64 + 1));
/// pi.init_orthogonal(0.01, &mut rng(0));
/// let (mut out, mut action) = ([0.0f32], [0.0]);
/// pi.act_with(&[0.5, -0.5, 1.0], &mut ForwardBuf::for_mlp(&pi), &mut out, &mut action);
/// assert_eq!(action[0], out[0] as f64); // Gaussian head: the mean is the action
/// assert!(action[0] != 0.0 && action[0].abs() < 0.1); // output gain 0.01
/// // The flat parameter view round-trips.
/// let mut copy = Mlp::new(3, &[64, 64], 1, Activation::Tanh, Head::Gaussian);
/// copy.set_params_flat(&pi.params_flat())?;
/// assert_eq!(copy, pi);
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "MlpFields")]
pub struct Mlp {
    obs_dim: usize,
    hidden: Vec<usize>,
    out_dim: usize,
    activation: Activation,
    head: Head,
    layers: Vec<Layer>,
    /// State-independent log standard deviation (Gaussian head only).
    pub log_std: Vec<f32>,
    /// Optional observation normaliser applied before the first layer.
    pub norm: Option<RunningNorm>,
}

/// The serialised fields of an [`Mlp`], checked by `TryFrom` on the way in.
#[derive(Deserialize)]
struct MlpFields {
    obs_dim: usize,
    hidden: Vec<usize>,
    out_dim: usize,
    activation: Activation,
    head: Head,
    layers: Vec<Layer>,
    log_std: Vec<f32>,
    norm: Option<RunningNorm>,
}

impl TryFrom<MlpFields> for Mlp {
    type Error = CoreError;

    fn try_from(f: MlpFields) -> Result<Self> {
        let m = Mlp::from_layers(f.layers, f.activation, f.head, f.log_std, f.norm)?;
        if (m.obs_dim, &m.hidden, m.out_dim) != (f.obs_dim, &f.hidden, f.out_dim) {
            return Err(CoreError::config(
                "mlp",
                format!(
                    "stored sizes (obs_dim {}, hidden {:?}, out_dim {}) disagree with its layers (obs_dim {}, hidden {:?}, out_dim {})",
                    f.obs_dim, f.hidden, f.out_dim, m.obs_dim, m.hidden, m.out_dim
                ),
            ));
        }
        Ok(m)
    }
}

impl Mlp {
    /// A network of the given shape with zero weights (and log std 0 for a
    /// Gaussian head).
    pub fn new(
        obs_dim: usize,
        hidden: &[usize],
        out_dim: usize,
        activation: Activation,
        head: Head,
    ) -> Self {
        let mut sizes = vec![obs_dim];
        sizes.extend_from_slice(hidden);
        sizes.push(out_dim);
        let layers = sizes.windows(2).map(|s| Layer::zeros(s[0], s[1])).collect();
        Mlp {
            obs_dim,
            hidden: hidden.to_vec(),
            out_dim,
            activation,
            head,
            layers,
            log_std: if head == Head::Gaussian {
                vec![0.0; out_dim]
            } else {
                Vec::new()
            },
            norm: None,
        }
    }

    /// Builds a network from its layers (checking that widths chain).
    ///
    /// # Errors
    ///
    /// [`CoreError::Config`] for no layers or a layer without outputs;
    /// [`CoreError::Dimension`] when a layer's input width is not the
    /// previous layer's output width, when a layer's `w` or `b` has the
    /// wrong length, when a Gaussian head's `log_std` is not one entry per
    /// output, or when `norm` is not as wide as the input.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::{Activation, CoreError, Head, Layer, Mlp};
    /// let layers = vec![Layer::zeros(3, 8), Layer::zeros(8, 2)];
    /// let net = Mlp::from_layers(layers, Activation::Relu, Head::Linear, vec![], None)?;
    /// assert_eq!((net.obs_dim(), net.out_dim()), (3, 2));
    /// assert_eq!(net.hidden(), [8]);
    /// let broken = vec![Layer::zeros(3, 8), Layer::zeros(4, 2)];
    /// let e = Mlp::from_layers(broken, Activation::Relu, Head::Linear, vec![], None).unwrap_err();
    /// assert!(matches!(e, CoreError::Dimension { expected: 8, got: 4, .. }), "{e}");
    /// // A Gaussian head needs one log std per output.
    /// let one = vec![Layer::zeros(3, 2)];
    /// assert!(Mlp::from_layers(one, Activation::Tanh, Head::Gaussian, vec![0.0], None).is_err());
    /// # Ok::<(), CoreError>(())
    /// ```
    pub fn from_layers(
        layers: Vec<Layer>,
        activation: Activation,
        head: Head,
        log_std: Vec<f32>,
        norm: Option<RunningNorm>,
    ) -> Result<Self> {
        if layers.is_empty() {
            return Err(CoreError::config(
                "layers",
                "an MLP needs at least one layer",
            ));
        }
        for (k, pair) in layers.windows(2).enumerate() {
            if pair[0].fan_out != pair[1].fan_in {
                return Err(CoreError::Dimension {
                    what: format!("input of layer {}", k + 1),
                    expected: pair[0].fan_out,
                    got: pair[1].fan_in,
                });
            }
        }
        for (k, l) in layers.iter().enumerate() {
            let expected = l
                .fan_in
                .checked_mul(l.fan_out)
                .and_then(|n| n.checked_add(l.fan_out));
            if l.fan_out == 0 {
                return Err(CoreError::config(
                    "layers",
                    format!("layer {k} has no outputs (fan_out 0)"),
                ));
            }
            if Some(l.w.len()) != l.fan_in.checked_mul(l.fan_out) || l.b.len() != l.fan_out {
                return Err(CoreError::Dimension {
                    what: format!("parameters of layer {k}"),
                    expected: expected.unwrap_or(usize::MAX),
                    got: l.w.len() + l.b.len(),
                });
            }
        }
        let obs_dim = layers[0].fan_in;
        let out_dim = layers.last().map(|l| l.fan_out).unwrap_or(0);
        if head == Head::Gaussian && log_std.len() != out_dim {
            return Err(CoreError::Dimension {
                what: "log_std".into(),
                expected: out_dim,
                got: log_std.len(),
            });
        }
        if let Some(n) = &norm
            && n.dim() != obs_dim
        {
            return Err(CoreError::Dimension {
                what: "observation normaliser".into(),
                expected: obs_dim,
                got: n.dim(),
            });
        }
        let hidden = layers[..layers.len() - 1]
            .iter()
            .map(|l| l.fan_out)
            .collect();
        Ok(Mlp {
            obs_dim,
            hidden,
            out_dim,
            activation,
            head,
            layers,
            log_std,
            norm,
        })
    }

    /// Initialises weights as PPO implementations do: orthogonal matrices
    /// with gain `sqrt(2)` for hidden layers and `out_gain` for the output
    /// layer (0.01 for a policy head, 1 for a value head), zero biases.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::{Activation, Head, Mlp, rng::rng};
    /// let mut net = Mlp::new(4, &[], 4, Activation::Tanh, Head::Linear);
    /// net.init_orthogonal(1.0, &mut rng(0));
    /// let l = &net.layers()[0]; // the output layer, gain 1: W Wᵀ = I
    /// for a in 0..4 {
    ///     for b in 0..4 {
    ///         let dot: f32 = (0..4).map(|i| l.weight(a, i) * l.weight(b, i)).sum();
    ///         assert!((dot - if a == b { 1.0 } else { 0.0 }).abs() < 1e-5);
    ///     }
    /// }
    /// assert!(l.b.iter().all(|b| *b == 0.0));
    /// ```
    pub fn init_orthogonal(&mut self, out_gain: f32, rng: &mut Rng) {
        let n = self.layers.len();
        for (k, l) in self.layers.iter_mut().enumerate() {
            let gain = if k + 1 == n { out_gain } else { 2f32.sqrt() };
            let q = orthogonal(l.fan_out, l.fan_in, rng);
            for o in 0..l.fan_out {
                for i in 0..l.fan_in {
                    l.w[i * l.fan_out + o] = gain * q[o * l.fan_in + i];
                }
            }
            l.b.iter_mut().for_each(|b| *b = 0.0);
        }
    }

    /// Initialises weights `N(0, 1/fan_in)` and zero biases (the numpy peer's
    /// initialisation).
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::{Activation, Head, Mlp, rng::rng};
    /// let net = |seed| {
    ///     let mut m = Mlp::new(400, &[], 50, Activation::Tanh, Head::Linear);
    ///     m.init_normal(&mut rng(seed));
    ///     m
    /// };
    /// assert_eq!(net(1), net(1)); // reproducible
    /// assert_ne!(net(1), net(2));
    /// let one = net(1);
    /// let w = &one.layers()[0].w; // 20 000 draws of N(0, 1/400)
    /// let var = w.iter().map(|x| (x * x) as f64).sum::<f64>() / w.len() as f64;
    /// assert!((var * 400.0 - 1.0).abs() < 0.05, "{var}");
    /// ```
    pub fn init_normal(&mut self, rng: &mut Rng) {
        for l in &mut self.layers {
            let s = 1.0 / (l.fan_in as f32).sqrt();
            for w in &mut l.w {
                let z: f32 = rng.sample(StandardNormal);
                *w = z * s;
            }
            l.b.iter_mut().for_each(|b| *b = 0.0);
        }
    }

    /// Input width.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    /// Output width (action dimension, number of logits or scores).
    pub fn out_dim(&self) -> usize {
        self.out_dim
    }
    /// Hidden widths; empty for a linear map.
    pub fn hidden(&self) -> &[usize] {
        &self.hidden
    }
    /// Hidden activation.
    pub fn activation(&self) -> Activation {
        self.activation
    }
    /// Output head.
    pub fn head(&self) -> Head {
        self.head
    }
    /// The layers, input first.
    pub fn layers(&self) -> &[Layer] {
        &self.layers
    }
    /// Mutable layers (for gradient trainers). Shapes must not change.
    pub fn layers_mut(&mut self) -> &mut [Layer] {
        &mut self.layers
    }
    /// Widest layer (for scratch buffers).
    pub fn max_width(&self) -> usize {
        self.layers.iter().map(|l| l.fan_out).max().unwrap_or(0)
    }
    /// FLOPs of one forward pass, thesis convention.
    pub fn flops(&self) -> u64 {
        self.layers
            .iter()
            .map(|l| 2 * (l.fan_in * l.fan_out) as u64)
            .sum()
    }
    /// Number of weights and biases (the length of the flat view).
    pub fn num_params(&self) -> usize {
        self.layers.iter().map(Layer::num_params).sum()
    }

    /// Flat view of the weights and biases, layer by layer, weights
    /// (input-major) then biases. The log std and the normaliser are not
    /// part of it.
    pub fn params_flat(&self) -> Vec<f64> {
        let mut v = Vec::with_capacity(self.num_params());
        for l in &self.layers {
            v.extend(l.w.iter().map(|x| *x as f64));
            v.extend(l.b.iter().map(|x| *x as f64));
        }
        v
    }

    /// Sets the weights and biases from a flat view (see
    /// [`Mlp::params_flat`]).
    ///
    /// # Errors
    ///
    /// [`CoreError::Dimension`] if `p` is not [`Mlp::num_params`] long; the
    /// network is then unchanged.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::{Activation, Head, Mlp};
    /// let mut net = Mlp::new(2, &[], 1, Activation::Tanh, Head::Linear);
    /// net.set_params_flat(&[1.0, 2.0, 0.5])?; // weights of inputs 0 and 1, then the bias
    /// assert_eq!((net.layers()[0].weight(0, 1), net.layers()[0].b[0]), (2.0, 0.5));
    /// assert!(net.set_params_flat(&[1.0, 2.0]).is_err());
    /// assert_eq!(net.params_flat(), [1.0, 2.0, 0.5]);
    /// # Ok::<(), caaps_core::CoreError>(())
    /// ```
    pub fn set_params_flat(&mut self, p: &[f64]) -> Result<()> {
        if p.len() != self.num_params() {
            return Err(CoreError::Dimension {
                what: "flat parameter vector".into(),
                expected: self.num_params(),
                got: p.len(),
            });
        }
        let mut k = 0;
        for l in &mut self.layers {
            for w in l.w.iter_mut().chain(l.b.iter_mut()) {
                *w = p[k] as f32;
                k += 1;
            }
        }
        Ok(())
    }

    /// Whether any weight, bias, log std or normaliser statistic is NaN or
    /// infinite; returns where.
    pub fn find_non_finite(&self) -> Option<String> {
        self.first_non_finite().map(|(at, _)| at)
    }

    /// The first NaN or infinite weight, bias, log std or normaliser
    /// statistic: where (`layers.1.weight`, `log_std`, `obs_norm`) and its
    /// value.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::{Activation, Head, Mlp};
    /// let mut net = Mlp::new(2, &[4], 1, Activation::Tanh, Head::Gaussian);
    /// assert_eq!(net.first_non_finite(), None);
    /// net.layers_mut()[1].b[0] = f32::INFINITY;
    /// assert_eq!(net.first_non_finite(), Some(("layers.1.bias".into(), f64::INFINITY)));
    /// assert_eq!(net.find_non_finite().as_deref(), Some("layers.1.bias"));
    /// ```
    pub fn first_non_finite(&self) -> Option<(String, f64)> {
        let bad = |v: &[f32]| v.iter().find(|x| !x.is_finite()).map(|x| *x as f64);
        for (k, l) in self.layers.iter().enumerate() {
            if let Some(x) = bad(&l.w) {
                return Some((format!("layers.{k}.weight"), x));
            }
            if let Some(x) = bad(&l.b) {
                return Some((format!("layers.{k}.bias"), x));
            }
        }
        if let Some(x) = bad(&self.log_std) {
            return Some(("log_std".into(), x));
        }
        if let Some(n) = &self.norm
            && let Some(x) = n
                .mean
                .iter()
                .chain(&n.var)
                .chain(std::iter::once(&n.count))
                .find(|x| !x.is_finite())
        {
            return Some(("obs_norm".into(), *x));
        }
        None
    }

    /// Forward pass on an already normalised `f32` input; the output lands
    /// in `out` (`out_dim` long).
    ///
    /// # Panics
    ///
    /// With debug assertions on, if `x` is not `obs_dim` long or `out` not
    /// `out_dim` long; in any build, if `x` is longer or `out` shorter.
    #[inline]
    pub fn forward_f32(&self, x: &[f32], buf: &mut ForwardBuf, out: &mut [f32]) {
        // Only the hidden buffers: `forward` has taken `buf.input` out while
        // it runs, and resizing it here would allocate on every call.
        buf.ensure_hidden(self);
        let n = self.layers.len();
        if n == 1 {
            dense(&self.layers[0].w, &self.layers[0].b, x, out);
            return;
        }
        let ForwardBuf { a, b, .. } = buf;
        let l0 = &self.layers[0];
        dense(&l0.w, &l0.b, x, &mut a[..l0.fan_out]);
        self.activation.apply(&mut a[..l0.fan_out]);
        let (mut cur, mut nxt) = (a, b);
        for l in &self.layers[1..n - 1] {
            dense(&l.w, &l.b, &cur[..l.fan_in], &mut nxt[..l.fan_out]);
            self.activation.apply(&mut nxt[..l.fan_out]);
            std::mem::swap(&mut cur, &mut nxt);
        }
        let last = &self.layers[n - 1];
        dense(&last.w, &last.b, &cur[..last.fan_in], out);
    }

    /// Normalises `obs` (if the network has a normaliser) into `f32`.
    ///
    /// # Examples
    ///
    /// [`Mlp::forward`] is this followed by [`Mlp::forward_f32`]:
    ///
    /// ```
    /// use caaps_core::{Activation, ForwardBuf, Head, Mlp, RunningNorm, rng::rng};
    /// let mut net = Mlp::new(2, &[4], 1, Activation::Tanh, Head::Linear);
    /// net.init_normal(&mut rng(2));
    /// net.norm = Some(RunningNorm::from_stats(vec![1.0, 0.0], vec![4.0, 1.0], 10.0));
    /// let mut x = [0.0f32; 2];
    /// net.prepare_input(&[3.0, 0.5], &mut x);
    /// assert!((x[0] - 1.0).abs() < 1e-6 && (x[1] - 0.5).abs() < 1e-6); // (3 - 1) / 2
    /// let (mut a, mut b, mut buf) = ([0.0f32], [0.0f32], ForwardBuf::default());
    /// net.forward_f32(&x, &mut buf, &mut a);
    /// net.forward(&[3.0, 0.5], &mut buf, &mut b);
    /// assert_eq!(a, b);
    /// ```
    #[inline]
    pub fn prepare_input(&self, obs: &[f64], input: &mut [f32]) {
        match &self.norm {
            Some(n) => n.apply(obs, input),
            None => {
                for (i, o) in input.iter_mut().zip(obs) {
                    *i = *o as f32;
                }
            }
        }
    }

    /// Full forward pass from a raw observation: normalisation, layers.
    ///
    /// See [`ForwardBuf`] for an example.
    ///
    /// # Panics
    ///
    /// If `obs` is not [`Mlp::obs_dim`] long (naming both lengths); with
    /// debug assertions on, if `out` is not `out_dim` long; in any build,
    /// if it is shorter.
    #[inline]
    pub fn forward(&self, obs: &[f64], buf: &mut ForwardBuf, out: &mut [f32]) {
        assert_eq!(
            obs.len(),
            self.obs_dim,
            "Mlp::forward: an observation of {} values for a network of {} inputs",
            obs.len(),
            self.obs_dim
        );
        buf.ensure(self);
        let mut input = std::mem::take(&mut buf.input);
        self.prepare_input(obs, &mut input[..self.obs_dim]);
        self.forward_f32(&input[..self.obs_dim], buf, out);
        buf.input = input;
    }

    /// The number of rows of a batch of `input_len` inputs and `out_len`
    /// outputs (`None` for a network without outputs, which has nothing to
    /// compute).
    ///
    /// # Panics
    ///
    /// If `out_len` is not a whole number of rows, or `input_len` is not
    /// `batch x obs_dim`.
    fn batch_rows(&self, input_len: usize, out_len: usize) -> Option<usize> {
        if self.out_dim == 0 {
            return None;
        }
        assert_eq!(
            out_len % self.out_dim,
            0,
            "forward_batch: out is not batch x out_dim"
        );
        let batch = out_len / self.out_dim;
        assert_eq!(
            input_len,
            batch * self.obs_dim,
            "forward_batch: the input is not batch x obs_dim"
        );
        Some(batch)
    }

    /// Forward pass of a batch of already normalised `f32` inputs: `x` is
    /// `batch x obs_dim` and `out` is `batch x out_dim`, both row-major, with
    /// `batch = out.len() / out_dim`. Row `r` of `out` is bit-identical to
    /// [`Mlp::forward_f32`] of row `r` of `x`: every layer is one
    /// [`dense_batch`] over the batch and the activation is applied
    /// element-wise with the same function.
    ///
    /// # Panics
    ///
    /// If `out` is not a whole number of rows, or `x` is not `batch x
    /// obs_dim`.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::{Activation, BatchBuf, ForwardBuf, Head, Mlp, rng::rng};
    /// let mut net = Mlp::new(2, &[8], 4, Activation::Tanh, Head::Linear);
    /// net.init_normal(&mut rng(1));
    /// let x = [0.5f32, -1.0, /* row 1: */ 2.0, 0.25];
    /// let mut out = [0.0f32; 8];
    /// net.forward_batch_f32(&x, &mut BatchBuf::default(), &mut out);
    /// let mut row1 = [0.0f32; 4];
    /// net.forward_f32(&x[2..], &mut ForwardBuf::default(), &mut row1);
    /// assert_eq!(out[4..], row1);
    /// ```
    pub fn forward_batch_f32(&self, x: &[f32], buf: &mut BatchBuf, out: &mut [f32]) {
        let Some(batch) = self.batch_rows(x.len(), out.len()) else {
            return;
        };
        buf.ensure_hidden(self, batch);
        let n = self.layers.len();
        if n == 1 {
            dense_batch(&self.layers[0].w, &self.layers[0].b, x, out);
            return;
        }
        let BatchBuf { a, b, .. } = buf;
        let l0 = &self.layers[0];
        dense_batch(&l0.w, &l0.b, x, &mut a[..batch * l0.fan_out]);
        self.activation.apply(&mut a[..batch * l0.fan_out]);
        let (mut cur, mut nxt) = (a, b);
        for l in &self.layers[1..n - 1] {
            dense_batch(
                &l.w,
                &l.b,
                &cur[..batch * l.fan_in],
                &mut nxt[..batch * l.fan_out],
            );
            self.activation.apply(&mut nxt[..batch * l.fan_out]);
            std::mem::swap(&mut cur, &mut nxt);
        }
        let last = &self.layers[n - 1];
        dense_batch(&last.w, &last.b, &cur[..batch * last.fan_in], out);
    }

    /// Full forward pass of a batch of raw observations (`obs` row-major,
    /// `batch x obs_dim`, with `batch = out.len() / out_dim`): each row
    /// through [`Mlp::prepare_input`], then [`Mlp::forward_batch_f32`]. Row
    /// `r` of `out` is bit-identical to [`Mlp::forward`] of row `r`.
    ///
    /// # Panics
    ///
    /// If `out` is not a whole number of rows, or `obs` is not `batch x
    /// obs_dim`.
    ///
    /// # Examples
    ///
    /// With a normaliser and a categorical head (four logits per row):
    ///
    /// ```
    /// use caaps_core::{Activation, BatchBuf, ForwardBuf, Head, Mlp, RunningNorm, rng::rng};
    /// let mut net = Mlp::new(2, &[16], 4, Activation::Tanh, Head::Categorical);
    /// net.init_normal(&mut rng(3));
    /// net.norm = Some(RunningNorm::from_stats(vec![1.0, -1.0], vec![4.0, 0.25], 50.0));
    /// let obs = [0.5, 2.0, /* row 1: */ -3.0, 0.0, /* row 2: */ 1.0, -1.0];
    /// let mut logits = [0.0f32; 3 * 4];
    /// net.forward_batch(&obs, &mut BatchBuf::default(), &mut logits);
    /// let mut one = [0.0f32; 4];
    /// for r in 0..3 {
    ///     net.forward(&obs[2 * r..2 * r + 2], &mut ForwardBuf::default(), &mut one);
    ///     assert_eq!(logits[4 * r..4 * r + 4], one);
    /// }
    /// ```
    pub fn forward_batch(&self, obs: &[f64], buf: &mut BatchBuf, out: &mut [f32]) {
        let Some(batch) = self.batch_rows(obs.len(), out.len()) else {
            return;
        };
        let d = self.obs_dim;
        let mut input = std::mem::take(&mut buf.input);
        if input.len() < batch * d {
            input.resize(batch * d, 0.0);
        }
        if d > 0 {
            for (o, i) in obs.chunks_exact(d).zip(input.chunks_exact_mut(d)) {
                self.prepare_input(o, i);
            }
        }
        self.forward_batch_f32(&input[..batch * d], buf, out);
        buf.input = input;
    }

    /// The deterministic action for `obs` (Gaussian mean, argmax of the
    /// logits, or raw outputs), written to `action` as `f64`. `out` is a
    /// scratch of `out_dim` floats.
    ///
    /// See [`Mlp`] and [`Head`] for examples.
    ///
    /// # Panics
    ///
    /// As [`Mlp::forward`] for `out`; and for a categorical head, if
    /// `action` is empty.
    #[inline]
    pub fn act_with(&self, obs: &[f64], buf: &mut ForwardBuf, out: &mut [f32], action: &mut [f64]) {
        self.forward(obs, buf, out);
        match self.head {
            Head::Categorical => action[0] = argmax(out) as f64,
            _ => {
                for (a, o) in action.iter_mut().zip(out.iter()) {
                    *a = *o as f64;
                }
            }
        }
    }

    /// Length of the action slice this network writes (1 for a categorical
    /// head).
    pub fn action_dim(&self) -> usize {
        if self.head == Head::Categorical {
            1
        } else {
            self.out_dim
        }
    }
}

/// A `rows x cols` matrix (row-major) with orthonormal rows or columns,
/// whichever are fewer: Gram-Schmidt on a Gaussian matrix.
fn orthogonal(rows: usize, cols: usize, rng: &mut Rng) -> Vec<f32> {
    let (n, m) = if rows <= cols {
        (rows, cols)
    } else {
        (cols, rows)
    };
    // n vectors of length m, orthonormalised.
    let mut v: Vec<Vec<f64>> = (0..n)
        .map(|_| {
            (0..m)
                .map(|_| rng.sample::<f64, _>(StandardNormal))
                .collect()
        })
        .collect();
    for i in 0..n {
        for j in 0..i {
            let d: f64 = (0..m).map(|k| v[i][k] * v[j][k]).sum();
            let (head, tail) = v.split_at_mut(i);
            for (a, b) in tail[0].iter_mut().zip(&head[j]) {
                *a -= d * b;
            }
        }
        let norm = v[i].iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-12);
        v[i].iter_mut().for_each(|x| *x /= norm);
    }
    let mut out = vec![0.0f32; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            out[r * cols + c] = if rows <= cols { v[r][c] } else { v[c][r] } as f32;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::rng;

    #[test]
    #[should_panic(expected = "an observation of 2 values for a network of 3 inputs")]
    fn a_short_observation_is_refused() {
        let net = Mlp::new(3, &[4], 1, Activation::Tanh, Head::Linear);
        net.forward(&[0.0, 1.0], &mut ForwardBuf::default(), &mut [0.0]);
    }

    #[test]
    #[should_panic(expected = "5 values are not whole rows of 2")]
    fn a_partial_row_of_normaliser_statistics_is_refused() {
        RunningNorm::new(2).update(&[1.0, 2.0, 3.0, 4.0, 5.0]);
    }

    /// A network of the given shape with random weights and biases (weights
    /// scaled up so that the tanh sees its whole range) and, optionally, a
    /// normaliser; and a batch of observations for it.
    fn random_case(
        obs_dim: usize,
        hidden: &[usize],
        out_dim: usize,
        activation: Activation,
        norm: bool,
        batch: usize,
        seed: u64,
    ) -> (Mlp, Vec<f64>) {
        use rand::RngExt;
        let mut r = rng(seed);
        let mut m = Mlp::new(obs_dim, hidden, out_dim, activation, Head::Gaussian);
        m.init_normal(&mut r);
        for l in m.layers_mut() {
            l.w.iter_mut().for_each(|w| *w *= 2.0);
            l.b.iter_mut().for_each(|b| *b = r.random_range(-1.0..1.0));
        }
        if norm {
            let mean = (0..obs_dim).map(|_| r.random_range(-1.0..1.0)).collect();
            let var = (0..obs_dim).map(|_| r.random_range(0.01..4.0)).collect();
            m.norm = Some(RunningNorm::from_stats(mean, var, 100.0));
        }
        let obs = (0..batch * obs_dim)
            .map(|_| r.random_range(-4.0..4.0))
            .collect();
        (m, obs)
    }

    /// `forward_batch` against `forward` row by row, compared as bits.
    fn check_forward_batch(m: &Mlp, obs: &[f64], buf: &mut BatchBuf) {
        let (d, k) = (m.obs_dim(), m.out_dim());
        // Without inputs the batch is whatever `obs` cannot say: take 5.
        let batch = obs.len().checked_div(d).unwrap_or(5);
        let mut out = vec![f32::NAN; batch * k];
        m.forward_batch(obs, buf, &mut out);
        let mut one = vec![0.0f32; k];
        let mut fbuf = ForwardBuf::default();
        for r in 0..batch {
            m.forward(&obs[r * d..(r + 1) * d], &mut fbuf, &mut one);
            for o in 0..k {
                assert_eq!(
                    out[r * k + o].to_bits(),
                    one[o].to_bits(),
                    "hidden {:?}, obs {d}, out {k}, batch {batch}: row {r} output {o}",
                    m.hidden()
                );
            }
        }
    }

    #[test]
    fn forward_batch_thesis_shapes() {
        let mut buf = BatchBuf::default(); // reused across shapes and batches
        let shapes: [&[usize]; 6] = [&[], &[64], &[64, 64], &[64, 64, 64], &[8], &[16]];
        for (s, h) in shapes.iter().enumerate() {
            for (obs, out) in [(3, 1), (15, 3), (3, 4)] {
                for batch in [1, 7, 16, 64, 256, 300] {
                    for norm in [false, true] {
                        let seed = (s * 1000 + batch * 2 + norm as usize) as u64;
                        let (m, x) = random_case(obs, h, out, Activation::Tanh, norm, batch, seed);
                        check_forward_batch(&m, &x, &mut buf);
                    }
                }
            }
        }
        // No inputs at all: every row is the network of a zero input.
        let (m, _) = random_case(0, &[5], 2, Activation::Tanh, false, 0, 1);
        check_forward_batch(&m, &[], &mut buf);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(48))]
        #[test]
        fn forward_batch_is_forward_row_by_row(
            obs_dim in 1usize..20,
            hidden in proptest::prop_oneof![
                proptest::collection::vec(1usize..80, 0..4),
                proptest::sample::select(vec![
                    vec![], vec![64], vec![64, 64], vec![64, 64, 64], vec![8], vec![16],
                ]),
            ],
            out_dim in 1usize..12,
            relu in proptest::prelude::any::<bool>(),
            norm in proptest::prelude::any::<bool>(),
            batch in 1usize..300,
            seed in proptest::prelude::any::<u64>(),
        ) {
            let act = if relu { Activation::Relu } else { Activation::Tanh };
            let (m, x) = random_case(obs_dim, &hidden, out_dim, act, norm, batch, seed);
            check_forward_batch(&m, &x, &mut BatchBuf::default());
        }
    }

    #[test]
    fn thesis_flops() {
        let shapes: [&[usize]; 4] = [&[], &[64], &[64, 64], &[64, 64, 64]];
        let f: Vec<u64> = shapes
            .iter()
            .map(|h| Mlp::new(15, h, 3, Activation::Tanh, Head::Gaussian).flops())
            .collect();
        assert_eq!(f, vec![90, 2304, 10496, 18688]);
        assert_eq!(
            Mlp::new(44, &[12], 3, Activation::Tanh, Head::Linear).flops(),
            1128
        );
    }

    #[test]
    fn forward_matches_naive_f64() {
        let mut m = Mlp::new(3, &[8, 5], 2, Activation::Tanh, Head::Gaussian);
        m.init_normal(&mut rng(3));
        let x = [0.3, -1.2, 0.7];
        let mut buf = ForwardBuf::for_mlp(&m);
        let mut out = [0.0f32; 2];
        m.forward(&x, &mut buf, &mut out);
        let mut h: Vec<f64> = x.to_vec();
        for (k, l) in m.layers().iter().enumerate() {
            let mut y = vec![0.0f64; l.fan_out];
            for (o, yo) in y.iter_mut().enumerate() {
                *yo = l.b[o] as f64
                    + (0..l.fan_in)
                        .map(|i| l.weight(o, i) as f64 * h[i])
                        .sum::<f64>();
                if k + 1 < m.layers().len() {
                    *yo = yo.tanh();
                }
            }
            h = y;
        }
        for o in 0..2 {
            assert!(
                (out[o] as f64 - h[o]).abs() < 1e-5,
                "{} vs {}",
                out[o],
                h[o]
            );
        }
    }

    #[test]
    fn flat_params_roundtrip_and_orthogonal() {
        let mut m = Mlp::new(4, &[6], 2, Activation::Tanh, Head::Categorical);
        m.init_orthogonal(1.0, &mut rng(1));
        let p = m.params_flat();
        assert_eq!(p.len(), 4 * 6 + 6 + 6 * 2 + 2);
        let mut m2 = Mlp::new(4, &[6], 2, Activation::Tanh, Head::Categorical);
        m2.set_params_flat(&p).unwrap();
        assert_eq!(m, m2);
        assert!(m2.set_params_flat(&p[1..]).is_err());
        // first layer: 6 x 4 with orthonormal rows? 6 > 4, so columns (as
        // vectors over the 6 outputs) are orthonormal, scaled by sqrt 2.
        let l = &m.layers()[0];
        for i in 0..4 {
            for j in 0..4 {
                let d: f32 = (0..6).map(|o| l.weight(o, i) * l.weight(o, j)).sum();
                let want = if i == j { 2.0 } else { 0.0 };
                assert!((d - want).abs() < 1e-4);
            }
        }
    }
}
