//! Networks and normalisers read back from a checkpoint are checked on the
//! way in (found by fuzzing the checkpoint reader, docs/RELIABILITY.md,
//! "Fuzzing"): a corrupt state is an error, not a network whose forward pass
//! panics on resume.

use caaps_core::{Activation, Head, Layer, Mlp, RunningNorm};
use serde_json::{Value, json};

fn net() -> Mlp {
    let mut m = Mlp::new(3, &[4], 2, Activation::Tanh, Head::Gaussian);
    m.norm = Some(RunningNorm::new(3));
    m
}

/// A change to a serialised network.
type Edit = Box<dyn FnOnce(&mut Value)>;

fn with(mut v: Value, edit: impl FnOnce(&mut Value)) -> Result<Mlp, String> {
    edit(&mut v);
    serde_json::from_value::<Mlp>(v).map_err(|e| e.to_string())
}

#[test]
fn a_network_round_trips() {
    let m = net();
    let back: Mlp = serde_json::from_str(&serde_json::to_string(&m).unwrap()).unwrap();
    assert_eq!(back, m);
    // The normaliser's coefficients are recomputed: the forward pass runs.
    let mut buf = caaps_core::ForwardBuf::for_mlp(&back);
    let mut out = [0.0_f32; 2];
    back.forward(&[0.1, 0.2, 0.3], &mut buf, &mut out);
}

#[test]
fn corrupt_networks_are_errors() {
    let v = serde_json::to_value(net()).unwrap();
    let cases: Vec<(&str, Edit)> = vec![
        (
            "parameters of layer 0",
            Box::new(|v| {
                v["layers"][0]["w"].as_array_mut().unwrap().pop();
            }),
        ),
        (
            "disagree with its layers",
            Box::new(|v| v["obs_dim"] = json!(5)),
        ),
        (
            "input of layer 1",
            Box::new(|v| v["layers"][1]["fan_in"] = json!(7)),
        ),
        (
            "no outputs",
            Box::new(|v| {
                v["layers"][1] = json!({"fan_in": 4, "fan_out": 0, "w": [], "b": []});
            }),
        ),
        (
            "parameters of layer 0",
            Box::new(|v| v["layers"][0]["fan_in"] = json!(u64::MAX)),
        ),
        (
            "`clip` is -1",
            Box::new(|v| v["norm"]["clip"] = json!(-1.0)),
        ),
        (
            "`mean` has 3 entries but `var` has 2",
            Box::new(|v| {
                v["norm"]["var"].as_array_mut().unwrap().pop();
            }),
        ),
        ("`eps` is -1", Box::new(|v| v["norm"]["eps"] = json!(-1.0))),
    ];
    for (want, edit) in cases {
        let e = with(v.clone(), edit).expect_err(want);
        assert!(e.contains(want), "{want:?} not in {e:?}");
    }
}

#[test]
fn from_layers_refuses_overflowing_and_empty_layers() {
    let huge = Layer {
        fan_in: usize::MAX,
        fan_out: 2,
        w: vec![],
        b: vec![0.0; 2],
    };
    assert!(Mlp::from_layers(vec![huge], Activation::Tanh, Head::Linear, vec![], None).is_err());
    let empty = Layer::zeros(1 << 40, 0);
    let e = Mlp::from_layers(vec![empty], Activation::Tanh, Head::Linear, vec![], None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no outputs"), "{e}");
}
