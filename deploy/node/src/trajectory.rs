//! The predicted therapist window as `trajectory_msgs/JointTrajectory`, for a ros2_control
//! `joint_trajectory_controller`: the header stamp is the newest input sample's time and the
//! points are the model's rows from the chosen horizon to the last the bundle predicts, each
//! `time_from_start` = its horizon at the stream's rate (horizon k at 333 Hz: k × 3.003 ms).
//!
//! Each point is held to the joint limits and the velocity clamp the JointState output obeys.
//! When the guard did not publish a fresh prediction (a hold, or a ramp back after a fault or
//! a stale period) the trajectory is that one guarded output at the horizon, so a controller
//! following the trajectory is never ahead of the guard. [`TrajectoryBuilder`] rewrites one
//! message in place: publishing a trajectory allocates nothing after start-up.

use crate::bundle::Layout;
use crate::guard::{Limits, Output};
use crate::msg::{Header, JointTrajectory, JointTrajectoryPoint, RosDuration, Shared, Time};
use dyad_torchscript::FEATURES;
use std::sync::Arc;

/// One trajectory message, rewritten in place for each publish.
pub struct TrajectoryBuilder {
    msg: Arc<JointTrajectory>,
    /// Points not in use now, kept with their buffers so a longer trajectory allocates none.
    spare: Vec<JointTrajectoryPoint>,
    period_ns: f64,
}

impl TrajectoryBuilder {
    /// For a bundle of `layout`: its joints and rate, room for every horizon it predicts.
    pub fn new(layout: &Layout) -> TrajectoryBuilder {
        let point = || JointTrajectoryPoint {
            positions: Vec::with_capacity(4),
            velocities: Vec::with_capacity(4),
            accelerations: Vec::new(),
            effort: Vec::new(),
            time_from_start: RosDuration::default(),
        };
        let max_points = layout.max_future_distance + 1;
        TrajectoryBuilder {
            msg: Arc::new(JointTrajectory {
                header: Header {
                    stamp: Time::default(),
                    frame_id: String::new(),
                },
                joint_names: layout.joints.to_vec(),
                points: Vec::with_capacity(max_points),
            }),
            spare: (0..max_points).map(|_| point()).collect(),
            period_ns: 1e9 / layout.rate_hz,
        }
    }

    /// The trajectory for an answer stamped `stamp` at horizon `future_distance`: `rows` (the
    /// model's rows from that horizon on, `FEATURES` values each, already limited with
    /// [`limit_rows`]) when the guard published them fresh, else the guarded `output` alone.
    pub fn update(
        &mut self,
        stamp: Time,
        future_distance: usize,
        output: &Output,
        rows: Option<&[f64]>,
    ) -> Shared<JointTrajectory> {
        let msg = Arc::make_mut(&mut self.msg);
        msg.header.stamp = stamp;
        self.spare.extend(msg.points.drain(..).rev());
        let fresh = rows.filter(|_| !output.held && !output.step_limited);
        // The guarded output is one row of the same layout.
        for (i, row) in fresh.unwrap_or(&output.state).chunks_exact(FEATURES).enumerate() {
            let Some(mut p) = self.spare.pop() else {
                break;
            };
            p.positions.clear();
            p.positions.extend_from_slice(&row[..4]);
            p.velocities.clear();
            p.velocities.extend_from_slice(&row[4..]);
            let k = (future_distance + i) as f64;
            p.time_from_start = RosDuration::from_nanos((k * self.period_ns).round() as i64);
            msg.points.push(p);
        }
        Shared(Arc::clone(&self.msg))
    }
}

/// Holds each of `rows` (`FEATURES` values each, positions then velocities) to `limits`' joint
/// ranges and velocity clamp, as the guard holds the JointState output.
pub fn limit_rows(rows: &mut [f64], limits: &Limits) {
    for row in rows.chunks_exact_mut(FEATURES) {
        for (i, v) in row.iter_mut().enumerate() {
            let (lo, hi) = limits.range(i);
            *v = v.clamp(lo, hi);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layout() -> Layout {
        Layout::authors(-24).unwrap()
    }

    fn fresh(state: [f64; 8]) -> Output {
        Output {
            state,
            held: false,
            step_limited: false,
            clamped: false,
        }
    }

    #[test]
    fn points_follow_the_horizon_at_the_streams_rate() {
        let mut b = TrajectoryBuilder::new(&layout());
        let rows: Vec<f64> = (0..3 * FEATURES).map(|i| i as f64).collect();
        let m = b.update(Time::from_nanos(7), 2, &fresh([0.0; 8]), Some(&rows));
        let m = &m.0;
        assert_eq!(m.header.stamp, Time::from_nanos(7));
        assert_eq!(m.joint_names, layout().joints);
        assert_eq!(m.points.len(), 3);
        assert_eq!(m.points[0].time_from_start, RosDuration::from_nanos(6_006_006));
        assert_eq!(m.points[2].time_from_start, RosDuration::from_nanos(12_012_012));
        assert_eq!(m.points[1].positions, [8.0, 9.0, 10.0, 11.0]);
        assert_eq!(m.points[1].velocities, [12.0, 13.0, 14.0, 15.0]);
    }

    #[test]
    fn a_held_or_ramping_output_is_the_whole_trajectory() {
        let mut b = TrajectoryBuilder::new(&layout());
        let rows = vec![0.5f64; 10 * FEATURES];
        let state = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0];
        for out in [
            Output {
                held: true,
                ..fresh(state)
            },
            Output {
                step_limited: true,
                ..fresh(state)
            },
        ] {
            let m = b.update(Time::default(), 4, &out, Some(&rows));
            assert_eq!(m.0.points.len(), 1);
            assert_eq!(m.0.points[0].positions, [1.0, 2.0, 3.0, 4.0]);
            assert_eq!(m.0.points[0].velocities, [5.0, 6.0, 7.0, 8.0]);
            assert_eq!(m.0.points[0].time_from_start, RosDuration::from_nanos(12_012_012));
        }
        // Back to a full window: the points come back from the spares.
        let m = b.update(Time::default(), 4, &fresh(state), Some(&rows));
        assert_eq!(m.0.points.len(), 10);
    }

    #[test]
    fn rows_are_held_to_the_limits() {
        let limits = Limits {
            position_min_rad: [-1.0; 4],
            position_max_rad: [1.0; 4],
            velocity_max_rad_s: [2.0; 4],
            max_step_rad: [0.1; 4],
            max_step_rad_s: 1.0,
        };
        let mut rows = vec![5.0, -5.0, 0.5, 0.0, 3.0, -3.0, 1.0, 0.0];
        limit_rows(&mut rows, &limits);
        assert_eq!(rows, [1.0, -1.0, 0.5, 0.0, 2.0, -2.0, 1.0, 0.0]);
    }
}
