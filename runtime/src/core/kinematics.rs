//! The leg's kinematics from its three IMUs' attitudes and rates (the end
//! of Algorithm 1): the knee's angle and velocity, the knee's rate from the
//! gyros with their learnt biases removed, the ankle's angular acceleration
//! (the three-point backward difference at the call period), the foot's
//! sagittal rate, and the thigh's angle, rate and acceleration against the
//! vertical. One pipeline: the tick runs it, and so does the lab's replay
//! of recorded trials, so the replay is the runtime's estimator.

use crate::core::estimator::{along, angle_about, relative, velocity_about, without_heading, Quat};
use crate::core::filters::BackwardDifference;
use crate::core::filters::FilteredDerivative;
use crate::core::settings::EstimatorConfig;

/// What the estimator gives a tick (IMU order: thigh, shank, foot).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kinematics {
    pub knee_angle: f32,
    pub knee_velocity: f32,
    /// The knee's rate from the thigh and shank gyros, their learnt biases removed.
    pub knee_gyro_rate: f32,
    pub ankle_acceleration: f32,
    /// The foot's rate about its joint axis [rad/s] (the robust gait detector's input).
    pub foot_rate: f32,
    /// The thigh against the vertical about the knee's axis: angle, rate, acceleration.
    pub thigh: [f32; 3],
}

/// The differences the kinematics keep between calls.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LegKinematics {
    ankle_acceleration: BackwardDifference,
    /// The thigh's angular acceleration (filtered derivative of its rate).
    thigh_acceleration: FilteredDerivative,
}

impl LegKinematics {
    pub const fn new() -> Self {
        Self { ankle_acceleration: BackwardDifference::new(), thigh_acceleration: FilteredDerivative::new() }
    }

    /// The kinematics of attitudes `q`, gyro readings `gyro` and learnt gyro
    /// biases `bias`, `period_s` after the previous call; `derivative_pole`
    /// the thigh acceleration's filter pole at that period.
    pub fn update(
        &mut self,
        cfg: &EstimatorConfig,
        q: &[Quat; 3],
        gyro: &[[f32; 3]; 3],
        bias: &[[f32; 3]; 3],
        derivative_pole: f32,
        period_s: f32,
    ) -> Kinematics {
        let axes = &cfg.joint_axis;
        // Each segment's heading removed once (Algorithm 1), shared by the joints.
        let level = [without_heading(&q[0]), without_heading(&q[1]), without_heading(&q[2])];
        let knee = relative(&level[0], &level[1]);
        let knee_angle = angle_about(&knee, &axes[0]);
        let knee_velocity = velocity_about(&knee, &gyro[0], &gyro[1], &axes[0]);
        let unbiased = |i: usize| [gyro[i][0] - bias[i][0], gyro[i][1] - bias[i][1], gyro[i][2] - bias[i][2]];
        let knee_gyro_rate = velocity_about(&knee, &unbiased(0), &unbiased(1), &axes[0]);
        let ankle_velocity = velocity_about(&relative(&level[1], &level[2]), &gyro[1], &gyro[2], &axes[1]);
        let ankle_acceleration = self.ankle_acceleration.update(ankle_velocity, period_s);
        // The thigh against the (heading-free) earth frame, about the knee's
        // axis: the earth's heading-free frame is the identity, so the
        // relative rotation is the thigh's own.
        let thigh_angle = angle_about(&level[0], &axes[0]);
        let thigh_rate = along(&gyro[0], &axes[0]);
        let thigh_accel = self.thigh_acceleration.update(thigh_rate, derivative_pole, period_s);
        let foot_rate = along(&gyro[2], &axes[2]);
        Kinematics {
            knee_angle,
            knee_velocity,
            knee_gyro_rate,
            ankle_acceleration,
            foot_rate,
            thigh: [thigh_angle, thigh_rate, thigh_accel],
        }
    }
}
