//! The policy network in tch: PRIMAL's VGG encoder + single-step LSTM, without
//! the value and blocking heads (REFERENCE.md "Network"):
//!
//! ```text
//! maps B×4×V×V ─ conv3x3(4→R/4) ReLU ─ conv3x3 ReLU ─ conv3x3 ReLU ─ maxpool2
//!              ─ conv3x3(R/4→R/2) ReLU ×3 ─ maxpool2 ─ conv2x2(R/2→R−12) ReLU ─ flatten
//! goal B×3 ─ Linear(3→12)
//! cat = [conv features, goal features]  (R)
//! h = ReLU(fc2(ReLU(fc1(cat)))) + cat
//! LSTM(R→R), one step from zero state ─ Linear(R→5) = logits
//! ```
//!
//! With a zero initial state the LSTM's recurrent weights and its forget gate
//! have no effect (c = i·g, h = o·tanh(c)), so at load time the input weights of
//! the i, g and o gates (PyTorch order i, f, g, o) are kept and fused with both
//! biases: the same function, a quarter less work. Temperature and softmax belong
//! to the planner, which receives logits.

use crate::policy::model_file::{ModelFile, NetConfig};
use crate::policy::precision::Precision;
use tch::{Device, Kind, Tensor};

struct Layer {
    weight: Tensor,
    bias: Tensor,
}

pub struct Network {
    config: NetConfig,
    precision: Precision,
    device: Device,
    convs: Vec<Layer>,
    conv3: Layer,
    goal: Layer,
    fc1: Layer,
    fc2: Layer,
    lstm: Lstm,
    policy: Layer,
}

/// The single-step LSTM's weights.
enum Lstm {
    /// Inference: input weights of the i, g, o gates (3R×R) and their fused biases.
    Fused(Layer),
    /// Training: PyTorch's parameters as they are (trainable leaves), fused on
    /// every forward pass so that gradients reach them.
    Full { weight_ih: Tensor, bias_ih: Tensor, bias_hh: Tensor },
}

/// Rows [0,R) i, [R,2R) f, [2R,3R) g, [3R,4R) o of a gate tensor: keeps i, g, o.
fn keep_igo(t: &Tensor, r: i64) -> Tensor {
    Tensor::cat(&[t.narrow(0, 0, r), t.narrow(0, 2 * r, 2 * r)], 0)
}

impl Network {
    /// Builds the network from a checked model file (shapes are guaranteed by
    /// [`ModelFile::load`], so nothing here can mismatch).
    pub fn new(file: &ModelFile, precision: Precision, device: Device) -> Network {
        let kind = precision.kind();
        let tensor = |name: &str| -> Tensor {
            let (shape, values) = file.tensor(name).expect("model file checked against the architecture");
            let dims: Vec<i64> = shape.iter().map(|&d| d as i64).collect();
            Tensor::from_slice(values).reshape(dims.as_slice())
        };
        let to = |t: Tensor| t.to_device(device).to_kind(kind).contiguous();
        let layer = |name: &str| Layer {
            weight: to(tensor(&format!("{name}.weight"))),
            bias: to(tensor(&format!("{name}.bias"))),
        };
        let r = file.config().hidden as i64;
        let w_ih = tensor("lstm.weight_ih_l0");
        let b = tensor("lstm.bias_ih_l0") + tensor("lstm.bias_hh_l0");
        let lstm = Lstm::Fused(Layer { weight: to(keep_igo(&w_ih, r)), bias: to(keep_igo(&b, r)) });
        Network::assemble(file.config(), precision, device, layer, lstm)
    }

    /// A network over trainable tensors (training): `params` holds every tensor
    /// of [`NetConfig::parameters`] by name, f32 leaves on `device` that the
    /// optimiser updates in place. The network keeps shallow copies (same
    /// storage and gradients), so it always computes with the current values.
    /// With `Precision::Bf16` the forward pass casts weights and activations to
    /// bfloat16 on the fly (mixed precision: the leaves stay f32).
    pub fn from_parameters(
        config: NetConfig,
        params: &[(String, Tensor)],
        precision: Precision,
        device: Device,
    ) -> Network {
        let find = |name: &str| -> Tensor {
            params.iter().find(|(n, _)| n == name).map(|(_, t)| t.shallow_clone()).expect("every parameter is given")
        };
        let layer = |name: &str| Layer { weight: find(&format!("{name}.weight")), bias: find(&format!("{name}.bias")) };
        let lstm = Lstm::Full {
            weight_ih: find("lstm.weight_ih_l0"),
            bias_ih: find("lstm.bias_ih_l0"),
            bias_hh: find("lstm.bias_hh_l0"),
        };
        Network::assemble(config, precision, device, layer, lstm)
    }

    /// The layers in the architecture's order, however their tensors were made.
    fn assemble(
        config: NetConfig,
        precision: Precision,
        device: Device,
        layer: impl Fn(&str) -> Layer,
        lstm: Lstm,
    ) -> Network {
        Network {
            config,
            precision,
            device,
            convs: ["conv1a", "conv1b", "conv1c", "conv2a", "conv2b", "conv2c"].iter().map(|n| layer(n)).collect(),
            conv3: layer("conv3"),
            goal: layer("goal"),
            fc1: layer("fc1"),
            fc2: layer("fc2"),
            lstm,
            policy: layer("policy"),
        }
    }

    pub fn config(&self) -> NetConfig {
        self.config
    }

    pub fn precision(&self) -> Precision {
        self.precision
    }

    pub fn device(&self) -> Device {
        self.device
    }

    /// Logits (B×5, f32 on the CPU) for maps (B×4×V×V) and goal vectors (B×3),
    /// given in f32. Callers run it under `tch::no_grad`.
    pub fn forward(&self, maps: &Tensor, vectors: &Tensor) -> Tensor {
        self.forward_on_device(maps, vectors).to_device(Device::Cpu)
    }

    /// [`Network::forward`] leaving the f32 logits on the network's device:
    /// the one forward pass of inference and training.
    pub fn forward_on_device(&self, maps: &Tensor, vectors: &Tensor) -> Tensor {
        let kind = self.precision.kind();
        // A no-op for inference weights (already in `kind`); the mixed-precision
        // cast for trainable f32 leaves.
        let w = |t: &Tensor| t.to_kind(kind);
        let mut x = maps.to_device(self.device).to_kind(kind);
        for (i, conv) in self.convs.iter().enumerate() {
            x = x.conv2d(&w(&conv.weight), Some(&w(&conv.bias)), [1, 1], [1, 1], [1, 1], 1).relu();
            if i == 2 || i == 5 {
                x = x.max_pool2d([2, 2], [2, 2], [0, 0], [1, 1], false);
            }
        }
        x = x
            .conv2d(&w(&self.conv3.weight), Some(&w(&self.conv3.bias)), [1, 1], [0, 0], [1, 1], 1)
            .relu()
            .flatten(1, -1);
        let g = vectors.to_device(self.device).to_kind(kind).linear(&w(&self.goal.weight), Some(&w(&self.goal.bias)));
        let cat = Tensor::cat(&[x, g], 1);
        let h = cat.linear(&w(&self.fc1.weight), Some(&w(&self.fc1.bias))).relu();
        let h = h.linear(&w(&self.fc2.weight), Some(&w(&self.fc2.bias))).relu() + &cat;
        let gates = match &self.lstm {
            Lstm::Fused(l) => h.linear(&l.weight, Some(&l.bias)),
            Lstm::Full { weight_ih, bias_ih, bias_hh } => {
                let r = self.config.hidden as i64;
                let bias = keep_igo(bias_ih, r) + keep_igo(bias_hh, r);
                h.linear(&w(&keep_igo(weight_ih, r)), Some(&w(&bias)))
            }
        }
        .chunk(3, 1);
        let c = gates[0].sigmoid() * gates[1].tanh();
        let h = gates[2].sigmoid() * c.tanh();
        h.linear(&w(&self.policy.weight), Some(&w(&self.policy.bias))).to_kind(Kind::Float)
    }
}
