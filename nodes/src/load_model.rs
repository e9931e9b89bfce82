//! The load-model node: turns the rig's sensor frame into the load-motor current that
//! emulates a load, with a law of `hil_models::emulation`.

use anyhow::{Result, anyhow};
use hil_models::emulation::{EmulationInput, Emulator, EmulatorRig};
use hil_models::rig::RigParams;
use hil_runtime::graph::NodeKind;
use hil_runtime::node::{Io, Node, Setup};

/// Publishes `cmd` (current `i`, A, and the estimates it used).
pub struct LoadModel {
    emulator: Emulator,
}

impl LoadModel {
    /// Loads the rig and load files of the node's spec.
    pub fn new(setup: &Setup) -> Result<LoadModel> {
        let NodeKind::LoadModel { rig, load, law } = &setup.node.kind else {
            return Err(anyhow!("node `{}` is not a LoadModel", setup.node.name));
        };
        let rig_path = setup.path(rig);
        let rig = RigParams::load(&rig_path).map_err(|e| anyhow!("{e}"))?;
        let er = EmulatorRig::from_rig(&rig, setup.period()).ok_or_else(|| {
            anyhow!(
                "rig file {} has no load_motor (with its amplifier)",
                rig_path.display()
            )
        })?;
        let load_path = setup.path(load);
        let spec = hil_models::load::load_spec_file(&load_path).map_err(|e| anyhow!("{e}"))?;
        let dir = load_path.parent().unwrap_or(std::path::Path::new("."));
        let load = spec.build(dir).map_err(|e| anyhow!("{e}"))?;
        law.validate(setup.period()).map_err(|e| anyhow!("{e}"))?;
        Ok(LoadModel {
            emulator: Emulator::new(law, load, er),
        })
    }
}

impl Node for LoadModel {
    fn cycle(&mut self, io: &mut Io) -> Result<()> {
        let s = io.input("sensors");
        let input = EmulationInput {
            t: io.t(),
            count1: s[0] as i64,
            count2: s[1] as i64,
            i1: s[2],
            edge_time2: s[3],
        };
        let out = self.emulator.step(&input);
        io.output("cmd").copy_from_slice(&[
            out.i,
            out.estimate.omega,
            out.estimate.alpha,
            out.torque_ref,
            out.omega_ref,
            out.i_ff,
            out.i_fb,
        ]);
        Ok(())
    }
}
