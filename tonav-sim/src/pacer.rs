//! [`SimPacer`]: the mission loop's time in the simulator.

use tonav_core::Timestamp;
use tonav_hw::{Clock, Pacer};

use crate::{Sim, SimError};

/// Simulated time moves only when the world steps: waiting steps it.
#[derive(Clone, Debug)]
pub struct SimPacer {
    sim: Sim,
}

impl SimPacer {
    /// A pacer on `sim`.
    #[must_use]
    pub fn new(sim: Sim) -> Self {
        Self { sim }
    }
}

impl Clock for SimPacer {
    fn now(&self) -> Timestamp {
        self.sim.now()
    }
}

impl Pacer for SimPacer {
    type Error = SimError;

    fn name(&self) -> &'static str {
        "simulator"
    }

    fn wait_until(&mut self, deadline: Timestamp) -> Result<(), SimError> {
        self.sim.run_until(deadline)
    }
}
