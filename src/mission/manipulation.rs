//! The manipulation stage as a state machine of the stages' shape
//! ([`super::stages::StageStep`]): 30 Hz chunks in, one impedance command per control
//! tick out, [`ManipulationMetrics`] at the end. It owns no device: the mission loop asks
//! the chunk source when a chunk is due, sends the commands and hands back the measured
//! joints.

use tonav_control::{ImpedanceController, ImpedanceGains, ImpedanceReference, MitOutput};
use tonav_core::{
    DEFAULT_CHUNK_STEP, JointLimits, JointState, JointVector, MitCommand, MitRanges,
    PIPER_ARM_JOINTS, TimeDelta, Timestamp,
};
use tonav_policy::executor::{ChunkExecutor, ChunkVelocities, ExecutorConfig};

use super::manipulation_meter::ManipulationMeter;
use super::stages::StageStep;
use super::{ArmChunk, CHUNK_LEN, ManipulationMetrics, MissionError};

const N: usize = PIPER_ARM_JOINTS;

/// What the stage needs besides the arm's state: its gains, limits and timing.
#[derive(Clone, Debug)]
pub(crate) struct ManipulationPlan {
    /// The impedance gains.
    pub(crate) gains: ImpedanceGains<N>,
    /// The chunk executor's configuration.
    pub(crate) executor: ExecutorConfig,
    /// The arm's joint limits.
    pub(crate) limits: JointLimits<N>,
    /// What the arm's drivers accept.
    pub(crate) ranges: MitRanges,
    /// The source's trajectory plus the settling time, s.
    pub(crate) duration_s: f64,
    /// The control period.
    pub(crate) period: TimeDelta,
    /// Contact: a joint torque norm above this, N·m, held this long, s.
    pub(crate) contact_torque_nm: f64,
    /// See `contact_torque_nm`.
    pub(crate) contact_debounce_s: f64,
}

/// See the module docs.
pub(crate) struct ManipulationStage {
    executor: ChunkExecutor<N, CHUNK_LEN>,
    impedance: ImpedanceController<N>,
    meter: ManipulationMeter<N>,
    metrics: ManipulationMetrics,
    t0: Timestamp,
    duration_s: f64,
    next_chunk: Timestamp,
    reference: ImpedanceReference<N>,
}

impl ManipulationStage {
    /// The stage from `t0`, holding the arm's position `q_rad` until the first chunk.
    ///
    /// # Errors
    /// [`MissionError::Config`] for gains, limits or an executor configuration that do
    /// not fit together.
    pub(crate) fn new(
        plan: &ManipulationPlan,
        t0: Timestamp,
        q_rad: &JointVector<N>,
    ) -> Result<Self, MissionError> {
        let config =
            |e: &dyn core::fmt::Display| MissionError::config("manipulation", e.to_string());
        let executor =
            ChunkExecutor::new(plan.executor, plan.limits, *q_rad).map_err(|e| config(&e))?;
        let impedance = ImpedanceController::new(plan.gains, plan.limits, plan.ranges)
            .map_err(|e| config(&e))?;
        Ok(Self {
            executor,
            impedance,
            meter: ManipulationMeter::new(
                t0,
                plan.period,
                DEFAULT_CHUNK_STEP,
                plan.contact_torque_nm,
                plan.contact_debounce_s,
            ),
            metrics: ManipulationMetrics::default(),
            t0,
            duration_s: plan.duration_s,
            next_chunk: t0,
            reference: ImpedanceReference::hold(*q_rad),
        })
    }

    /// Seconds since the stage started.
    pub(crate) fn elapsed_s(&self, now: Timestamp) -> f64 {
        now.checked_since(self.t0)
            .map_or(0.0, TimeDelta::as_secs_f64)
    }

    /// `true` once the trajectory and its settling time are over (checked first on every
    /// tick: nothing more is asked of the source then).
    pub(crate) fn is_over(&self, now: Timestamp) -> bool {
        self.elapsed_s(now) > self.duration_s
    }

    /// `true` when the next 30 Hz chunk is due at `now` (ask the source, then
    /// [`ManipulationStage::submit`] its answer).
    pub(crate) fn chunk_due(&self, now: Timestamp) -> bool {
        now >= self.next_chunk
    }

    /// The source's answer for the due chunk (`None`: it has none). A rejected chunk is
    /// counted; the first rejection of its reason is returned, in words, to be said.
    pub(crate) fn submit(&mut self, chunk: Option<&ArmChunk>, now: Timestamp) -> Option<String> {
        self.next_chunk = self.next_chunk.saturating_add(DEFAULT_CHUNK_STEP);
        let chunk = chunk?;
        self.metrics.chunks_submitted += 1;
        let rejection = match self.executor.submit(chunk, ChunkVelocities::Predicted, now) {
            Ok(accepted) => {
                self.metrics.chunk_samples_clamped += accepted.clamped_samples as u64;
                return None;
            }
            Err(rejection) => rejection,
        };
        self.metrics
            .record_rejection(self.elapsed_s(now), &rejection)
            .then(|| format!("chunk rejected ({}): {rejection}", rejection.reason()))
    }

    /// The commands for `now` (`Continue`), or `Done` once the trajectory and its
    /// settling time are over (then hold, and [`ManipulationStage::finish`]).
    ///
    /// # Errors
    /// [`MissionError::Config`] if the reference cannot be commanded (not finite).
    pub(crate) fn step(
        &mut self,
        now: Timestamp,
    ) -> Result<StageStep<MitOutput<N>, ()>, MissionError> {
        if self.is_over(now) {
            return Ok(StageStep::Done(()));
        }
        let r = self.executor.reference(now);
        self.reference = ImpedanceReference {
            q_ref_rad: r.position_rad,
            qd_ref_rad_s: r.velocity_rad_s,
            tau_ff_nm: JointVector::zeros(),
        };
        let cmd = self
            .impedance
            .mit_commands(&self.reference)
            .map_err(|e| MissionError::config("manipulation reference", e.to_string()))?;
        if !cmd.reference_clamped.is_empty() {
            self.metrics.clamped_ticks += 1;
        }
        Ok(StageStep::Continue(cmd))
    }

    /// The reference commanded on the last [`ManipulationStage::step`].
    pub(crate) fn reference(&self) -> &ImpedanceReference<N> {
        &self.reference
    }

    /// The joints measured after the tick's command, and whether the task has succeeded.
    pub(crate) fn measured(&mut self, now: Timestamp, state: &JointState<N>, succeeded: bool) {
        let torque = self
            .impedance
            .torque(&self.reference, state)
            .map_or(0.0, |o| o.torque_nm.norm());
        self.meter.tick(
            now,
            &self.reference.q_ref_rad,
            &self.reference.qd_ref_rad_s,
            &state.position_rad,
            torque,
            succeeded,
        );
    }

    /// The commands that hold `q_rad` (at zero velocity), if it can be commanded.
    pub(crate) fn hold(&self, q_rad: &JointVector<N>) -> Option<[MitCommand; N]> {
        self.impedance
            .mit_commands(&ImpedanceReference::hold(*q_rad))
            .ok()
            .map(|c| c.commands)
    }

    /// The stage's measurements, for the report.
    pub(crate) fn finish(self) -> ManipulationMetrics {
        let mut metrics = self.metrics;
        self.meter.finish(&mut metrics);
        metrics
    }

    /// The commands that hold the executor's reference at `now`.
    pub(crate) fn hold_reference(&self, now: Timestamp) -> Option<[MitCommand; N]> {
        self.hold(&self.executor.reference(now).position_rad)
    }
}

#[cfg(test)]
mod tests {
    use tonav_core::ActionVelocity;

    use super::*;

    fn plan(duration_s: f64) -> ManipulationPlan {
        ManipulationPlan {
            gains: ImpedanceGains::paper(),
            executor: ExecutorConfig::default(),
            limits: JointLimits::piper(),
            ranges: MitRanges::PIPER,
            duration_s,
            period: TimeDelta::from_millis(5),
            contact_torque_nm: 0.6,
            contact_debounce_s: 0.1,
        }
    }

    fn t(ms: u64) -> Timestamp {
        Timestamp::from_millis(ms).unwrap()
    }

    /// A chunk moving joint 1 from `q0` at `v` rad/s, stamped `at`.
    fn chunk(at: Timestamp, q0: f64, v: f64) -> ArmChunk {
        let mut c = ArmChunk::new(at, DEFAULT_CHUNK_STEP).unwrap();
        for i in 0..CHUNK_LEN {
            let s = i as f64 * DEFAULT_CHUNK_STEP.as_secs_f64();
            let mut q = JointVector::from([0.0, 1.0, -1.0, 0.0, 0.0, 0.0]);
            q[0] = q0 + v * s;
            let mut qd = JointVector::zeros();
            qd[0] = v;
            c.push(ActionVelocity::new(q, qd)).unwrap();
        }
        c
    }

    #[test]
    fn chunks_become_commands_at_the_control_rate_until_the_end() {
        let q0 = JointVector::from([0.0, 1.0, -1.0, 0.0, 0.0, 0.0]);
        let mut stage = ManipulationStage::new(&plan(0.5), t(0), &q0).unwrap();
        assert!(stage.chunk_due(t(0)));
        assert_eq!(stage.submit(Some(&chunk(t(0), 0.0, 0.3)), t(0)), None);
        assert!(!stage.chunk_due(t(5)));
        let mut ms = 0;
        let metrics = loop {
            match stage.step(t(ms)).unwrap() {
                StageStep::Continue(cmd) => {
                    // After the executor's 0.1 s cross-fade from rest, joint 1 follows
                    // the chunk: p_des = 0.3 t, v_des = 0.3.
                    let s = ms as f64 * 1e-3;
                    if ms >= 100 {
                        let c = cmd.commands[0];
                        assert!((c.p_des_rad - 0.3 * s).abs() < 1e-6, "{ms} ms: {c:?}");
                        assert!((c.v_des_rad_s - 0.3).abs() < 1e-6, "{ms} ms: {c:?}");
                    }
                    let state = JointState::at_rest(t(ms), stage.reference().q_ref_rad);
                    stage.measured(t(ms), &state, false);
                }
                StageStep::Done(()) => break stage.finish(),
                StageStep::Stop(r) => panic!("{r}"),
            }
            ms += 5;
        };
        assert!(ms > 500 && ms <= 510, "{ms}");
        assert_eq!(metrics.chunks_submitted, 1);
        assert_eq!(metrics.tracking_max_rad, 0.0);
    }

    #[test]
    fn a_jumping_chunk_is_rejected_and_said_once() {
        let q0 = JointVector::from([0.0, 1.0, -1.0, 0.0, 0.0, 0.0]);
        let mut stage = ManipulationStage::new(&plan(2.0), t(0), &q0).unwrap();
        let said = stage.submit(Some(&chunk(t(0), 1.0, 0.0)), t(0));
        assert!(said.is_some_and(|s| s.starts_with("chunk rejected (jump)")));
        assert_eq!(stage.submit(Some(&chunk(t(33), 1.0, 0.0)), t(33)), None);
        assert_eq!(stage.submit(None, t(66)), None);
        // The arm holds where it was.
        let StageStep::Continue(cmd) = stage.step(t(70)).unwrap() else {
            panic!("should continue");
        };
        assert_eq!(cmd.commands[0].p_des_rad, 0.0);
        assert_eq!(stage.hold(&q0).unwrap()[1].p_des_rad, 1.0);
        assert_eq!(stage.step(t(2_100)).unwrap(), StageStep::Done(()));
        let m = stage.finish();
        assert_eq!((m.chunks_submitted, m.chunks_rejected), (2, 2));
        assert_eq!(m.chunks_rejected_by_reason.get("jump"), Some(&2));
    }
}
