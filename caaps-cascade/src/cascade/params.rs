//! The flat parameter layout of the gates: gate 0's parameters, then gate
//! 1's, ..., each gate's in [`Mlp::params_flat`] order (the order of
//! caaps-pg's `grad::read_params` too). The factory reads it
//! ([`super::CascadeFactory::gates`]), the REINFORCE trainer steps Adam on
//! it and writes the trained cascade's parameters in it, and the file
//! reads it back; this module is the one place that knows it.

use caaps_core::Mlp;
use caaps_nn::grad;

use crate::error::Result;

/// Number of parameters of `gates` together.
pub(crate) fn num_params(gates: &[Mlp]) -> usize {
    gates.iter().map(Mlp::num_params).sum()
}

/// Gates shaped as `templates` (normalisers included) with the flat
/// parameters `params`; an error unless `params` has
/// [`num_params`]`(templates)` entries.
pub(crate) fn split(templates: &[Mlp], params: &[f64]) -> Result<Vec<Mlp>> {
    let n = num_params(templates);
    if params.len() != n {
        return Err(caaps_core::CoreError::Dimension {
            what: "cascade gate parameters".into(),
            expected: n,
            got: params.len(),
        }
        .into());
    }
    let mut k = 0;
    let mut out = Vec::with_capacity(templates.len());
    for t in templates {
        let mut g = t.clone();
        let m = g.num_params();
        g.set_params_flat(&params[k..k + m])?;
        k += m;
        out.push(g);
    }
    Ok(out)
}

/// The flat parameters of `gates` (inverse of [`split`]).
pub(crate) fn join(gates: &[Mlp]) -> Vec<f64> {
    gates.iter().flat_map(|g| g.params_flat()).collect()
}

/// The flat parameters of `gates` as the gradient trainer holds them
/// (the gates' own `f32` weights).
pub(crate) fn read_f32(gates: &[Mlp]) -> Vec<f32> {
    let mut flat: Vec<f32> = Vec::with_capacity(num_params(gates));
    for gate in gates {
        let mut q = vec![0.0f32; gate.num_params()];
        grad::read_params(gate, &mut q);
        flat.extend(q);
    }
    flat
}

/// Writes the flat `f32` parameters `flat` (layout of [`read_f32`]) into
/// `gates`.
pub(crate) fn write_f32(gates: &mut [Mlp], flat: &[f32]) {
    let mut k = 0;
    for gate in gates {
        let m = gate.num_params();
        grad::write_params(gate, &flat[k..k + m]);
        k += m;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use caaps_core::rng::rng;
    use caaps_core::{Activation, Head};

    fn gates() -> Vec<Mlp> {
        let mut r = rng(5);
        let mut gates = vec![
            Mlp::new(3, &[4], 1, Activation::Tanh, Head::Linear),
            Mlp::new(3, &[], 1, Activation::Tanh, Head::Linear),
        ];
        for g in &mut gates {
            g.init_normal(&mut r);
        }
        gates
    }

    #[test]
    fn gate_0_comes_first_and_split_inverts_join() {
        let gates = gates();
        let flat = join(&gates);
        assert_eq!(flat.len(), num_params(&gates));
        assert_eq!(flat.len(), (3 * 4 + 4) + (4 + 1) + (3 + 1));
        assert_eq!(flat[..gates[0].num_params()], gates[0].params_flat()[..]);
        let back = split(&gates, &flat).unwrap();
        assert_eq!(join(&back), flat);
        assert!(split(&gates, &flat[1..]).is_err());
    }

    #[test]
    fn the_f32_view_has_the_same_layout() {
        let mut gates = gates();
        let flat = read_f32(&gates);
        let wide: Vec<f64> = flat.iter().map(|x| *x as f64).collect();
        assert_eq!(wide, join(&gates));
        let shifted: Vec<f32> = flat.iter().map(|x| x + 1.0).collect();
        write_f32(&mut gates, &shifted);
        assert_eq!(read_f32(&gates), shifted);
    }
}
