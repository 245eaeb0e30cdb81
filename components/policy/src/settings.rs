//! The node's settings (launch file `[node.settings]`, TOML), with their defaults in one place.

use serde::{Deserialize, Serialize};

/// What the policy does when a deadline is missed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DeadlineReaction {
    /// Wait again (perception) or redo the step (motion), at most `max_retries` times in a row;
    /// the miss after that aborts.
    Retry,
    /// End the episode: hold the gripper at its measured pose, report aborted.
    Abort,
}

/// How the candidates of one observation are ordered ([`crate::choice::next_candidate`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CandidateOrder {
    /// The paper's policy: parts by their part score, then each part's best points.
    PartScore,
    /// The ablation without part score (the paper's Table 2): the points of every actionable
    /// part by their own score, over the whole cloud.
    PointScore,
    /// The random baseline: points of perceived actionable parts in a random order, each
    /// with a random primitive and one of the data collection's directions, drawn from
    /// `seed` and the observation's driver time.
    Random,
}

/// Settings of the `parta-policy` node. Every key is optional; unknown keys are errors.
/// Distances are metres in the world frame, durations seconds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PolicySettings {
    // --- choice -------------------------------------------------------------------------
    /// Parts scoring below this are not acted on; with `informed_actions` they are tried
    /// only after every candidate of the parts above it was refused. Default 0.05.
    pub min_part_score: f32,
    /// How candidates are ordered. Default `part-score` (the paper's policy).
    pub candidate_order: CandidateOrder,
    /// Seeds the `random` candidate order. Default 0.
    pub seed: u64,
    /// Most steps (actions) per episode. Default 8.
    pub step_budget: u32,
    /// Perceived progress (fraction of the nominal range) that ends the episode with success.
    /// Default 0.5.
    pub target_open_fraction: f64,
    /// Nominal opening range of doors and lids (rad): the smallest upper joint limit the world
    /// generator draws (top/bottom hinges: [1.2, 1.5], side hinges: [1.4, 1.9]). Default 1.2.
    pub hinge_range_rad: f64,
    /// Nominal opening range of drawers and slider lids (m): about the smallest travel the
    /// generator gives a drawer (0.6 × the shallowest body). Default 0.2.
    pub slider_range_m: f64,
    /// Perceived progress of a door counts from closed: its opening when tracking began is
    /// read as the angle between its normal and the front around it (the body's frame,
    /// closed neighbours), so a door found ajar needs less to count as open, as the task's
    /// truth does. `false`: from where it first stood. Default false.
    pub progress_from_closed: bool,
    /// Re-identification gate: a tracked part is the articulated instance (door, drawer or
    /// lid: the segmentation may confuse them) whose point centroid lies nearest to its last
    /// centroid, if within this distance. Default 0.35 (a 0.4 m door's centroid moves ~0.2 m
    /// in a step that opens it by 60°).
    pub reid_gate_m: f64,
    /// Bound the network's proposal by the part's perceived articulation
    /// ([`crate::choice::informed`]): handles are pulled, a push that can only close its part
    /// is passed over, and pulls follow the opening motion (doors: an arc about the likely
    /// hinge), points acted on without progress are not acted on again, and each acted door
    /// or drawer is tracked. `false` acts on the network's primitive and direction as they are
    /// (the paper's policy as written). Default false: see docs/benchmarks.md for both.
    pub informed_actions: bool,
    /// After each step, move the gripper back to its pose at the first observation (out of
    /// the camera's view) before the next observation: the networks never saw a gripper, and
    /// a gripper in the cloud is segmented as a part. Default false.
    pub park_between_steps: bool,
    /// Informed pulls on doors and lids: angle of the arc about the likely hinge (rad).
    /// Default 1.0 (past 0.5 of the widest hinge range the generator draws, 1.9 rad).
    pub door_pull_arc_rad: f64,
    /// Informed pulls on drawers and slider lids: travel along the front normal (m).
    /// Default 0.25.
    pub drawer_pull_distance_m: f64,
    /// Informed actions on a door or drawer with no handle seen on it: hook it instead
    /// ([`crate::opening::hook`]): the closed fingers come down behind the free edge of a door
    /// (near its top) or behind the top of a drawer's front, through the gap an ajar part
    /// leaves, and draw it open along its motion (a push from behind, in the paper's terms).
    /// A hook whose way down the cloud shows blocked is not tried. `false`: such parts get the
    /// network's proposal like any other (a pull on a flat face, which cannot grasp). Default
    /// false.
    pub hook_handleless_parts: bool,
    /// Hook: TCP distance behind the part's observed front face (m): the panel's thickness,
    /// half the closed pads' depth and a margin (the generator's fronts are 1.8–3.2 cm).
    /// Default 0.047.
    pub hook_behind_m: f64,
    /// Hook: how far in from a door's free edge (toward the hinge) the fingers go (m).
    /// Default 0.03.
    pub hook_edge_inset_m: f64,
    /// Hook: TCP distance below the top of the part's observed front (m). Default 0.04.
    pub hook_below_top_m: f64,
    /// Hook: half extents of the closed pads in the TCP frame (m), with which the way down
    /// is checked against the cloud. Default `[0.012, 0.022, 0.027]` (the sim's two
    /// 2 × 2 × 5 cm pads side by side, 2 mm to spare).
    pub hook_pads_half_extents_m: [f64; 3],
    /// Perception must be this much newer (driver time) than the end of the last motion, so
    /// the scene has come to rest. Default 0.3.
    pub settle_s: f64,

    // --- motion geometry (the conventions of `parta collect`'s trials) ------------------
    /// Pull: TCP distance in front of the point at the pre-contact pose. Default 0.035.
    pub pre_grasp_distance_m: f64,
    /// Pull: TCP depth behind the point the approach aims for. Default 0.008.
    pub grasp_depth_m: f64,
    /// Pull: stop the approach at the first contact of any gripper body (the trials' pull)
    /// instead of going on to the grasp pose. Default true. With informed actions, `false`
    /// grasps far better: a finger brushing the side of the handle it is about to straddle
    /// stops the grasp short, and the fingers then pinch the bar's front edge and slip
    /// (docs/results.md). The sim's palm hangs on a force-capped spring, as a compliant wrist
    /// does; a stiff arm without force control must keep it `true`.
    pub pull_stops_on_contact: bool,
    /// Pull: travel along the direction after the grasp. Default 0.12.
    pub pull_distance_m: f64,
    /// Push: gap between the closed finger tips and the surface at the pre-contact pose.
    /// Default 0.01.
    pub push_clearance_m: f64,
    /// Push: gap between the finger tips and the surface at the contact pose ("just off").
    /// Default 0.002.
    pub push_contact_gap_m: f64,
    /// Push: travel along the direction from the contact pose. Default 0.12.
    pub push_distance_m: f64,
    /// Distance from the TCP to the finger tips along the approach axis (the world's pad
    /// half-length). Default 0.025.
    pub finger_tip_offset_m: f64,
    /// Extra stand-off along the normal before the pre-contact pose, so the gripper arrives
    /// on the approach line rather than sweeping across the surface. Default 0.08.
    pub approach_standoff_m: f64,
    /// Retreat along the normal after the release. Default 0.08.
    pub retreat_distance_m: f64,
    /// Finger target when open (m from the centre line; half the gripper's 0.08 m opening).
    /// Default 0.04.
    pub finger_open_m: f64,
    /// Finger target when closed. Default 0.0.
    pub finger_closed_m: f64,
    /// Speed scale of transit segments (to and from the approach line). Default 0.5.
    pub transit_speed_scale: f64,
    /// Speed scale of the segment that may touch the part (approach to contact). Default 0.2.
    pub contact_speed_scale: f64,
    /// Speed scale of the pull / push along the direction and of finger motions. Default 0.3.
    pub interaction_speed_scale: f64,
    /// Box every waypoint must lie in: the trajectory's default workspace. Default
    /// `[-2, -2, 0]`.
    pub workspace_min_m: [f64; 3],
    /// Upper corner of the workspace box. Default `[2, 2, 2]`.
    pub workspace_max_m: [f64; 3],
    /// The gripper's own volume in its TCP frame (`+z` toward the finger tips), lower corner:
    /// cloud points inside it are the gripper itself and belong to no part (the networks never
    /// saw a gripper; segmented, it becomes a "door" that moves whenever the gripper does).
    /// Equal corners filter nothing: the default, `[0, 0, 0]`, so the paper's policy as
    /// written sees what the network gives it. The sim's palm and pads with 1.5 cm to spare:
    /// [`SIM_GRIPPER_BOX_MIN_M`] and [`SIM_GRIPPER_BOX_MAX_M`].
    pub gripper_box_min_m: [f64; 3],
    /// Upper corner of the gripper's volume. Default `[0, 0, 0]`.
    pub gripper_box_max_m: [f64; 3],
    /// After a stop on contact the trajectory brakes and refuses goals until stopped: the next
    /// goal waits for a `robot/state` slower than this (m/s, and rad/s for rotation).
    /// Default 0.01.
    pub rest_speed: f64,
    /// The driver runs the lockstep clock: every goal after a motion, and every observation,
    /// waits for the trajectory's report that it settled and froze the driver (an `Idle`
    /// status), never for a speed reading or a wall-clock moment, so each goal starts from one
    /// deterministic state; a step that moved nothing acts again on the same observation
    /// (see the node docs). Not a launch-file key: the node sets it from the graph's clock
    /// ([`parta_runtime::Runtime::clock`], `[graph] clock`).
    #[serde(skip)]
    pub lockstep: bool,

    // --- deadlines (wall clock) ---------------------------------------------------------
    /// Each goal's `start_deadline_ns` is its send time plus this. Default 0.25.
    pub goal_start_deadline_s: f64,
    /// Longest wait for a usable perception result. Default 5.
    pub perception_deadline_s: f64,
    /// Longest time from sending a goal to its terminal status. Default 20.
    pub motion_deadline_s: f64,
    /// Longest episode. Missing it always aborts. Default 180.
    pub episode_deadline_s: f64,
    /// Reaction to a missed perception deadline. Default `retry`.
    pub perception_deadline_reaction: DeadlineReaction,
    /// Reaction to a missed motion deadline. Default `abort`.
    pub motion_deadline_reaction: DeadlineReaction,
    /// Most retries in a row before a miss aborts. Default 2.
    pub max_retries: u32,
    /// Longest wait for the hold goal's terminal status when aborting. Default 1.
    pub hold_timeout_s: f64,

    // --- reporting ----------------------------------------------------------------------
    /// Period of the heartbeat on `health`. Default 1.
    pub heartbeat_period_s: f64,
    /// Where to write the episode summary as JSON; empty = nowhere. Default "".
    pub summary_file: String,
}

/// Lower corner of the sim gripper's volume in its TCP frame (palm 6 × 20 × 4 cm behind the
/// 5 cm pads, `parta_world::GripperConfig`'s defaults) with 1.5 cm to spare, for
/// [`PolicySettings::gripper_box_min_m`].
pub const SIM_GRIPPER_BOX_MIN_M: [f64; 3] = [-0.045, -0.115, -0.08];
/// Upper corner of the sim gripper's volume, for [`PolicySettings::gripper_box_max_m`].
pub const SIM_GRIPPER_BOX_MAX_M: [f64; 3] = [0.045, 0.115, 0.04];

impl Default for PolicySettings {
    fn default() -> Self {
        Self {
            min_part_score: 0.05,
            candidate_order: CandidateOrder::PartScore,
            seed: 0,
            step_budget: 8,
            target_open_fraction: 0.5,
            hinge_range_rad: 1.2,
            slider_range_m: 0.2,
            reid_gate_m: 0.35,
            progress_from_closed: false,
            informed_actions: false,
            park_between_steps: false,
            door_pull_arc_rad: 1.0,
            drawer_pull_distance_m: 0.25,
            hook_handleless_parts: false,
            hook_behind_m: 0.047,
            hook_edge_inset_m: 0.03,
            hook_below_top_m: 0.04,
            hook_pads_half_extents_m: [0.012, 0.022, 0.027],
            settle_s: 0.3,
            pre_grasp_distance_m: 0.035,
            grasp_depth_m: 0.008,
            pull_stops_on_contact: true,
            pull_distance_m: 0.12,
            push_clearance_m: 0.01,
            push_contact_gap_m: 0.002,
            push_distance_m: 0.12,
            finger_tip_offset_m: 0.025,
            approach_standoff_m: 0.08,
            retreat_distance_m: 0.08,
            finger_open_m: 0.04,
            finger_closed_m: 0.0,
            transit_speed_scale: 0.5,
            contact_speed_scale: 0.2,
            interaction_speed_scale: 0.3,
            workspace_min_m: [-2.0, -2.0, 0.0],
            workspace_max_m: [2.0, 2.0, 2.0],
            gripper_box_min_m: [0.0; 3],
            gripper_box_max_m: [0.0; 3],
            rest_speed: 0.01,
            lockstep: false,
            goal_start_deadline_s: 0.25,
            perception_deadline_s: 5.0,
            motion_deadline_s: 20.0,
            episode_deadline_s: 180.0,
            perception_deadline_reaction: DeadlineReaction::Retry,
            motion_deadline_reaction: DeadlineReaction::Abort,
            max_retries: 2,
            hold_timeout_s: 1.0,
            heartbeat_period_s: 1.0,
            summary_file: String::new(),
        }
    }
}

/// Why [`PolicySettings`] were refused; each case names the key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SettingsError {
    /// A value that must be finite and > 0 is not.
    #[error("settings.{key} = {value} must be finite and > 0")]
    NotPositive {
        /// The settings key.
        key: &'static str,
        /// Its value.
        value: f64,
    },
    /// A value that must be finite and ≥ 0 is not.
    #[error("settings.{key} = {value} must be finite and >= 0")]
    Negative {
        /// The settings key.
        key: &'static str,
        /// Its value.
        value: f64,
    },
    /// A speed scale is outside (0, 1].
    #[error("settings.{key} = {value} must be in (0, 1]")]
    SpeedScale {
        /// The settings key.
        key: &'static str,
        /// Its value.
        value: f64,
    },
    /// `step_budget` is 0.
    #[error("settings.step_budget must be at least 1")]
    StepBudget,
    /// The workspace box is empty or not finite.
    #[error("settings.workspace_min_m / workspace_max_m: {min:?} .. {max:?} is not a box")]
    Workspace {
        /// Lower corner.
        min: [f64; 3],
        /// Upper corner.
        max: [f64; 3],
    },
    /// The gripper's box is inverted or not finite.
    #[error(
        "settings.gripper_box_min_m / gripper_box_max_m: {min:?} .. {max:?} is not a box \
         (equal corners filter nothing)"
    )]
    GripperBox {
        /// Lower corner.
        min: [f64; 3],
        /// Upper corner.
        max: [f64; 3],
    },
    /// `finger_closed_m` is not below `finger_open_m`.
    #[error("settings.finger_closed_m = {closed} must be below finger_open_m = {open}")]
    Fingers {
        /// Closed target.
        closed: f64,
        /// Open target.
        open: f64,
    },
}

impl parta_runtime::NodeSettings for PolicySettings {
    fn check(&self) -> Result<(), String> {
        self.validate().map_err(|e| e.to_string())
    }
}

impl PolicySettings {
    /// Checks every value; the error names the key.
    pub fn validate(&self) -> Result<(), SettingsError> {
        let positive = [
            ("target_open_fraction", self.target_open_fraction),
            ("hinge_range_rad", self.hinge_range_rad),
            ("slider_range_m", self.slider_range_m),
            ("reid_gate_m", self.reid_gate_m),
            ("door_pull_arc_rad", self.door_pull_arc_rad),
            ("drawer_pull_distance_m", self.drawer_pull_distance_m),
            ("hook_behind_m", self.hook_behind_m),
            (
                "hook_pads_half_extents_m[0]",
                self.hook_pads_half_extents_m[0],
            ),
            (
                "hook_pads_half_extents_m[1]",
                self.hook_pads_half_extents_m[1],
            ),
            (
                "hook_pads_half_extents_m[2]",
                self.hook_pads_half_extents_m[2],
            ),
            ("pull_distance_m", self.pull_distance_m),
            ("push_distance_m", self.push_distance_m),
            ("rest_speed", self.rest_speed),
            ("goal_start_deadline_s", self.goal_start_deadline_s),
            ("perception_deadline_s", self.perception_deadline_s),
            ("motion_deadline_s", self.motion_deadline_s),
            ("episode_deadline_s", self.episode_deadline_s),
            ("hold_timeout_s", self.hold_timeout_s),
            ("heartbeat_period_s", self.heartbeat_period_s),
        ];
        for (key, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(SettingsError::NotPositive { key, value });
            }
        }
        let non_negative = [
            ("min_part_score", self.min_part_score as f64),
            ("settle_s", self.settle_s),
            ("pre_grasp_distance_m", self.pre_grasp_distance_m),
            ("grasp_depth_m", self.grasp_depth_m),
            ("push_clearance_m", self.push_clearance_m),
            ("push_contact_gap_m", self.push_contact_gap_m),
            ("finger_tip_offset_m", self.finger_tip_offset_m),
            ("approach_standoff_m", self.approach_standoff_m),
            ("retreat_distance_m", self.retreat_distance_m),
            ("hook_edge_inset_m", self.hook_edge_inset_m),
            ("hook_below_top_m", self.hook_below_top_m),
            ("finger_open_m", self.finger_open_m),
            ("finger_closed_m", self.finger_closed_m),
        ];
        for (key, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(SettingsError::Negative { key, value });
            }
        }
        for (key, value) in [
            ("transit_speed_scale", self.transit_speed_scale),
            ("contact_speed_scale", self.contact_speed_scale),
            ("interaction_speed_scale", self.interaction_speed_scale),
        ] {
            if !(value > 0.0 && value <= 1.0) {
                return Err(SettingsError::SpeedScale { key, value });
            }
        }
        if self.step_budget == 0 {
            return Err(SettingsError::StepBudget);
        }
        let (min, max) = (self.workspace_min_m, self.workspace_max_m);
        if !(0..3).all(|i| min[i].is_finite() && max[i].is_finite() && min[i] < max[i]) {
            return Err(SettingsError::Workspace { min, max });
        }
        let (min, max) = (self.gripper_box_min_m, self.gripper_box_max_m);
        if !(0..3).all(|i| min[i].is_finite() && max[i].is_finite() && min[i] <= max[i]) {
            return Err(SettingsError::GripperBox { min, max });
        }
        if self.finger_closed_m >= self.finger_open_m {
            return Err(SettingsError::Fingers {
                closed: self.finger_closed_m,
                open: self.finger_open_m,
            });
        }
        Ok(())
    }

    /// Whether `p` lies inside the workspace box.
    pub fn in_workspace(&self, p: &[f64; 3]) -> bool {
        (0..3).all(|i| p[i] >= self.workspace_min_m[i] && p[i] <= self.workspace_max_m[i])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_errors_name_the_key() {
        PolicySettings::default().validate().unwrap();
        let bad = PolicySettings {
            perception_deadline_s: -1.0,
            ..Default::default()
        };
        let text = bad.validate().unwrap_err().to_string();
        assert!(text.contains("perception_deadline_s"), "{text}");
        let bad = PolicySettings {
            contact_speed_scale: 1.5,
            ..Default::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(SettingsError::SpeedScale {
                key: "contact_speed_scale",
                ..
            })
        ));
        let inverted = PolicySettings {
            gripper_box_min_m: [0.0, 0.0, 0.1],
            gripper_box_max_m: [0.0, 0.0, 0.0],
            ..Default::default()
        };
        let text = inverted.validate().unwrap_err().to_string();
        assert!(text.contains("gripper_box_min_m"), "{text}");
        let nan = PolicySettings {
            gripper_box_max_m: [f64::NAN, 0.1, 0.1],
            ..Default::default()
        };
        assert!(matches!(
            nan.validate(),
            Err(SettingsError::GripperBox { .. })
        ));
        let off = PolicySettings {
            gripper_box_min_m: [0.0; 3],
            gripper_box_max_m: [0.0; 3],
            ..Default::default()
        };
        off.validate().expect("equal corners: no filter, but valid");
        let flat_pads = PolicySettings {
            hook_pads_half_extents_m: [0.01, 0.0, 0.02],
            ..Default::default()
        };
        let text = flat_pads.validate().unwrap_err().to_string();
        assert!(text.contains("hook_pads_half_extents_m[1]"), "{text}");
        let inset = PolicySettings {
            hook_edge_inset_m: f64::NAN,
            ..Default::default()
        };
        assert!(matches!(
            inset.validate(),
            Err(SettingsError::Negative {
                key: "hook_edge_inset_m",
                ..
            })
        ));
    }

    #[test]
    fn unknown_keys_are_refused_by_name() {
        let text = "step_budgt = 3";
        let err = toml::from_str::<PolicySettings>(text)
            .unwrap_err()
            .to_string();
        assert!(err.contains("step_budgt"), "{err}");
        let ok: PolicySettings =
            toml::from_str("perception_deadline_reaction = \"abort\"\nmax_retries = 1").unwrap();
        assert_eq!(ok.perception_deadline_reaction, DeadlineReaction::Abort);
        assert_eq!(ok.max_retries, 1);
        assert_eq!(ok.step_budget, 8);
    }
}
