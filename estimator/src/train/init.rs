//! Seeded initial weights.
//!
//! burn's flex backend draws every random tensor (the lazy parameter initialisers included) from
//! one process-wide generator. [`seeded_network`] seeds it and initialises every parameter at
//! once, in the module's fixed visiting order, so the starting point is a function of the seed
//! in a process that draws no other random tensor meanwhile (`bico train`, a study run). Other
//! threads drawing random tensors at the same moment (a parallel test harness) would change it:
//! the reproducibility tests therefore run each training in its own process. This module must
//! never change a network's structure or sizes.

use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::{Device, Tensor};

use crate::net::{BicoNet, BicoNetConfig};

/// Touches every parameter (forcing its lazy initialisation) and counts the values.
struct Touch(usize);

impl ModuleVisitor for Touch {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.0 += param.val().shape().num_elements();
    }
}

/// A network of `config` on `device` initialised right after seeding burn's generator with
/// `seed` (see the module documentation). Move it to an autodiff device with
/// `.to_device(&ad).train()`.
pub fn seeded_network(config: &BicoNetConfig, seed: u64, device: &Device) -> BicoNet {
    device.seed(seed);
    let model = BicoNet::new(config, device);
    let mut touch = Touch(0);
    model.visit(&mut touch);
    model
}
