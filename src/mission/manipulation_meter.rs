//! What the manipulation stage measures, beside its control loop: tracking error against
//! the commanded reference, the reference's jerk at the control rate, the measured
//! joints' jerk at 30 Hz, and contacts (the impedance torque's norm above a threshold,
//! debounced).

use std::collections::VecDeque;

use tonav_core::{JointVector, TimeDelta, Timestamp};

use super::ManipulationMetrics;

/// Accumulates one manipulation's measurements; [`ManipulationMeter::finish`] writes
/// them into the report's [`ManipulationMetrics`].
pub(crate) struct ManipulationMeter<const N: usize> {
    control_dt_s: f64,
    sample_step: TimeDelta,
    contact_torque_nm: f64,
    contact_debounce_s: f64,
    sq_err: f64,
    n_err: usize,
    tracking_max_rad: f64,
    qd_refs: VecDeque<JointVector<N>>,
    jerk_ref_sq: f64,
    jerk_ref_n: usize,
    samples: Vec<JointVector<N>>,
    next_sample: Timestamp,
    in_contact: bool,
    contact_change_since: Option<Timestamp>,
    contacts: u32,
    contact_losses: u32,
}

impl<const N: usize> ManipulationMeter<N> {
    /// A meter for a loop at `control_period` starting at `t0`; the measured joints are
    /// sampled every `sample_step` (the chunk rate); contact is a torque norm above
    /// `contact_torque_nm` for `contact_debounce_s`.
    pub(crate) fn new(
        t0: Timestamp,
        control_period: TimeDelta,
        sample_step: TimeDelta,
        contact_torque_nm: f64,
        contact_debounce_s: f64,
    ) -> Self {
        Self {
            control_dt_s: control_period.as_secs_f64(),
            sample_step,
            contact_torque_nm,
            contact_debounce_s,
            sq_err: 0.0,
            n_err: 0,
            tracking_max_rad: 0.0,
            qd_refs: VecDeque::with_capacity(3),
            jerk_ref_sq: 0.0,
            jerk_ref_n: 0,
            samples: Vec::new(),
            next_sample: t0,
            in_contact: false,
            contact_change_since: None,
            contacts: 0,
            contact_losses: 0,
        }
    }

    /// One control tick at `now`: the reference that was commanded, the joints measured
    /// after it, the impedance torque's norm, and whether the task has succeeded (a
    /// contact lost after success is not counted as a loss).
    pub(crate) fn tick(
        &mut self,
        now: Timestamp,
        q_ref: &JointVector<N>,
        qd_ref: &JointVector<N>,
        q_measured: &JointVector<N>,
        torque_norm_nm: f64,
        succeeded: bool,
    ) {
        let err = q_ref - q_measured;
        self.sq_err += err.norm_squared();
        self.n_err += N;
        self.tracking_max_rad = self.tracking_max_rad.max(err.amax());
        // Reference jerk at the control rate: second difference of qd_ref.
        if self.qd_refs.len() == 3 {
            self.qd_refs.pop_front();
        }
        self.qd_refs.push_back(*qd_ref);
        if let (Some(a), Some(b), Some(c)) = (
            self.qd_refs.front(),
            self.qd_refs.get(1),
            self.qd_refs.get(2),
        ) {
            let dt = self.control_dt_s;
            let j = (c - b * 2.0 + a) / (dt * dt);
            self.jerk_ref_sq += j.norm_squared();
            self.jerk_ref_n += N;
        }
        if now >= self.next_sample {
            self.samples.push(*q_measured);
            self.next_sample = self.next_sample.saturating_add(self.sample_step);
        }
        self.contact(now, torque_norm_nm > self.contact_torque_nm, succeeded);
    }

    fn contact(&mut self, now: Timestamp, want_contact: bool, succeeded: bool) {
        if want_contact == self.in_contact {
            self.contact_change_since = None;
            return;
        }
        let since = *self.contact_change_since.get_or_insert(now);
        let held_s = now.checked_since(since).map_or(0.0, TimeDelta::as_secs_f64);
        if held_s >= self.contact_debounce_s {
            self.in_contact = want_contact;
            self.contact_change_since = None;
            if want_contact {
                self.contacts += 1;
            } else if !succeeded {
                self.contact_losses += 1;
            }
        }
    }

    /// Writes the tracking, jerk and contact figures into `metrics`.
    pub(crate) fn finish(self, metrics: &mut ManipulationMetrics) {
        let rms = |sq: f64, n: usize| if n > 0 { (sq / n as f64).sqrt() } else { 0.0 };
        metrics.tracking_rms_rad = rms(self.sq_err, self.n_err);
        metrics.tracking_max_rad = self.tracking_max_rad;
        metrics.rms_jerk_reference_rad_s3 = rms(self.jerk_ref_sq, self.jerk_ref_n);
        // Measured jerk at the sample rate: third difference of the samples.
        let h = self.sample_step.as_secs_f64();
        let (mut jsq, mut jn) = (0.0, 0usize);
        for w in self.samples.windows(4) {
            let j = (w[3] - w[2] * 3.0 + w[1] * 3.0 - w[0]) / (h * h * h);
            jsq += j.norm_squared();
            jn += N;
        }
        metrics.rms_jerk_rad_s3 = rms(jsq, jn);
        metrics.contacts = self.contacts;
        metrics.contact_losses = self.contact_losses;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: TimeDelta = TimeDelta::from_millis(5);
    const STEP: TimeDelta = TimeDelta::from_millis(20);

    fn t(ms: u64) -> Timestamp {
        Timestamp::from_millis(ms).unwrap()
    }

    fn run(
        ticks: u64,
        q: impl Fn(f64) -> f64,
        torque: impl Fn(u64) -> f64,
        success_after: u64,
    ) -> ManipulationMetrics {
        let mut meter = ManipulationMeter::<1>::new(t(0), DT, STEP, 1.0, 0.02);
        for i in 0..ticks {
            let now = t(i * 5);
            let s = now.as_nanos() as f64 * 1e-9;
            let v = JointVector::from([q(s)]);
            // The reference velocity of q(t) = t^3 is 3 t^2: its jerk is 6 everywhere.
            let qd = JointVector::from([3.0 * s * s]);
            meter.tick(now, &v, &qd, &(v * 0.9), torque(i), i >= success_after);
        }
        let mut m = ManipulationMetrics::default();
        meter.finish(&mut m);
        m
    }

    #[test]
    fn jerk_of_a_cubic_is_six_and_tracking_error_is_measured() {
        let m = run(200, |s| s * s * s, |_| 0.0, u64::MAX);
        assert!((m.rms_jerk_reference_rad_s3 - 6.0).abs() < 1e-6, "{m:?}");
        // The measured joint is 0.9 q: jerk 5.4 at the sample rate.
        assert!((m.rms_jerk_rad_s3 - 5.4).abs() < 1e-6, "{m:?}");
        // Error 0.1 q, largest at the last tick (t = 0.995 s).
        assert!(
            (m.tracking_max_rad - 0.1 * 0.995f64.powi(3)).abs() < 1e-9,
            "{m:?}"
        );
        assert!(m.tracking_rms_rad > 0.0 && m.tracking_rms_rad < m.tracking_max_rad);
    }

    #[test]
    fn contacts_are_debounced_and_losses_after_success_do_not_count() {
        // Torque above 1 N·m on ticks 10..20 (50 ms, longer than the 20 ms debounce),
        // a 10 ms spike on ticks 30..32 (shorter: ignored), then 40..60 again.
        let torque = |i: u64| {
            if (10..20).contains(&i) || (30..32).contains(&i) || (40..60).contains(&i) {
                2.0
            } else {
                0.0
            }
        };
        let m = run(100, |_| 0.0, torque, u64::MAX);
        assert_eq!((m.contacts, m.contact_losses), (2, 2), "{m:?}");
        // Success before the second release: that release is not a loss.
        let m = run(100, |_| 0.0, torque, 50);
        assert_eq!((m.contacts, m.contact_losses), (2, 1), "{m:?}");
    }
}
