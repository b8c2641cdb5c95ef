"""Parameters of the baseline policies (SI units), one frozen model per policy.

Kept apart from the navigators so that :mod:`agent.params` can hold them without importing
the baselines (which import it).
"""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field, model_validator

__all__ = ["DecoupledParams", "DwaParams", "OrcaParams", "decoupled_gain_problems"]


def decoupled_gain_problems(gains: object) -> list[str]:
    """What is wrong with the decoupled tracker's gains (any object with the attributes of
    :class:`DecoupledParams`), one sentence each; empty when they are fine. The one rule for
    the ``[decoupled]`` table and for agent/decoupled.py's factory."""
    g = {name: getattr(gains, name) for name in DecoupledParams.model_fields}
    problems = [f"decoupled gain {name} must be finite and >= 0, got {value}"
                for name, value in g.items() if not (math.isfinite(value) and value >= 0.0)]
    if problems:
        return problems
    problems = [f"decoupled gain {name} must be > 0"
                for name in ("lookahead_m", "slow_m", "heading_step_rad", "k_heading", "k_goal",
                             "turn_in_place_rad") if g[name] == 0.0]
    if g["stop_m"] >= g["slow_m"]:
        problems.append(f"decoupled gains: stop_m ({g['stop_m']}) must be below "
                        f"slow_m ({g['slow_m']})")
    if g["turn_in_place_rad"] >= math.pi / 2 or g["heading_step_rad"] > math.pi / 4:
        problems.append("decoupled gains: turn_in_place_rad must be below pi/2 and "
                        "heading_step_rad at most pi/4")
    return problems


class DecoupledParams(BaseModel):
    """The decoupled tracker's gains (``[decoupled]``; agent/decoupled.py, SI units); the
    defaults suit a TurtleBot3 Burger at 5 Hz LiDAR.

    lookahead_m: pure-pursuit lookahead along the line. stop_m / slow_m: free travel ahead
    (m, for a disc of radius r_body + corridor_m swept straight) at which the forward speed
    is 0 / starts to drop linearly; a heading is free when its free travel is at least
    slow_m. heading_step_rad: spacing of the avoidance layer's candidate headings,
    hysteresis_rad its preference for the side it turned to last. turn_in_place_rad:
    beyond this heading error the robot turns on the spot, at k_heading rad/s per rad.
    k_goal (1/s): v <= k_goal * distance to the goal.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    lookahead_m: float = 0.3
    stop_m: float = 0.1
    slow_m: float = 0.45
    corridor_m: float = 0.03
    heading_step_rad: float = math.radians(5.0)
    hysteresis_rad: float = math.radians(20.0)
    turn_in_place_rad: float = math.pi / 3
    k_heading: float = 2.0
    k_goal: float = 1.0

    @model_validator(mode="after")
    def _gains_fit(self) -> DecoupledParams:
        problems = decoupled_gain_problems(self)
        if problems:
            raise ValueError("; ".join(problems))
        return self


class OrcaParams(BaseModel):
    """ORCA (RVO2) as one robot without communication runs it; see agent.baselines.orca.

    RVO2's example defaults (neighborDist 15, maxNeighbors 10, timeHorizon 10,
    timeHorizonObst 10) are for agents of radius ~2 at speed ~2 in arbitrary units; the
    defaults here are scaled to a TurtleBot3 Burger (0.22 m/s, 8 m LiDAR) among people.
    goal_slowdown_s and symmetry_break_rad shape the preferred velocity; k_heading and
    turn_in_place_rad convert ORCA's holonomic velocity into the unicycle's (v, omega).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    # 3 m: the closing speed of the robot (0.22 m/s) and a walking person (~1.3 m/s) over
    # the 2 s horizon; a neighbour farther than that cannot constrain this step. The
    # 8 m LiDAR sees farther, but its distant tracks only cost time.
    neighbor_dist_m: float = Field(3.0, gt=0.0, allow_inf_nan=False)
    max_neighbors: int = Field(10, gt=0)
    # 2 s: 0.44 m of own travel, about four body radii of look-ahead. RVO2's 10 s would
    # treat every neighbour within 10 s of closing as a threat and freeze the robot in a
    # crowd long before anything is near.
    time_horizon_s: float = Field(2.0, gt=0.0, allow_inf_nan=False)
    # 1 s: walls and pillars do not move, so they only need to be respected for as long
    # as the robot takes to stop or turn away; 0.22 m at v_max, five scan periods.
    time_horizon_obst_s: float = Field(1.0, gt=0.0, allow_inf_nan=False)
    # a wall's returns are replaced by chords within this of every return: RVO2's obstacle
    # preprocessing grows faster than the square of the segment count (160 one-beam
    # segments of a wall at 0.25 m: 125 ms). A chord can pass this far behind a return,
    # well inside the margin beyond r_body; 1 cm is the LDS-02's range noise.
    wall_tolerance_m: float = Field(0.01, gt=0.0, allow_inf_nan=False)
    # preferred speed min(v_max, distance / goal_slowdown_s): slow down within
    # v_max * 1 s = 0.22 m of the goal so that one scan period never overshoots it
    goal_slowdown_s: float = Field(1.0, gt=0.0, allow_inf_nan=False)
    # RVO2's own examples perturb the preferred velocities "to avoid deadlocks due to
    # perfect symmetry" (two robots meeting exactly head-on stop nose to nose for good).
    # Their random perturbation in the world frame would need a distinct random stream
    # per robot: two robots drawing the same one shift the same way and stay deadlocked.
    # Turning the preferred velocity a little to the right in every robot's own frame
    # breaks the symmetry the same way for all (keep right). 0.01 rad: 2 mm/s sideways
    # at v_max, enough to resolve an exact head-on meeting and invisible otherwise.
    symmetry_break_rad: float = Field(0.01, ge=0.0, le=math.pi / 8, allow_inf_nan=False)
    # heading gain (1/s): omega = k_heading * heading error, clipped to w_max
    k_heading: float = Field(2.0, gt=0.0, allow_inf_nan=False)
    # beyond this heading error (rad) the robot turns on the spot; at most pi/2 so that
    # the forward speed |u| cos(error) is never negative
    turn_in_place_rad: float = Field(math.pi / 3, gt=0.0, le=math.pi / 2, allow_inf_nan=False)


class DwaParams(BaseModel):
    """The dynamic window approach with Nav2 DWB's defaults; see agent.baselines.dwa.

    Values are those of Nav2's default configuration (ROS 2 Humble, whose default
    controller is DWB): "yaml" below is its parameter file
    https://github.com/ros-navigation/navigation2/blob/humble/nav2_bringup/params/nav2_params.yaml
    (controller_server.FollowPath and local_costmap); otherwise the plugin's own default
    as documented at https://docs.nav2.org/configuration/packages/configuring-dwb-controller.html
    and its sub-pages (dwb-params/controller.html, dwb-params/kinematic.html,
    dwb-plugins/standard_traj_generator.html, trajectory_critics/*.html). The source of
    each value is named beside it.

    Speeds are clipped to the robot's ``v_max`` / ``w_max`` (NavigatorParams). The robot
    drives forward only (yaml min_vel_x 0.0) and min_speed_xy / min_speed_theta are 0
    (yaml), so neither is a parameter. Critic scales may be 0 (DWB then skips the critic).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    # -- trajectory generation (StandardTrajectoryGenerator, XYThetaIterator) ----------
    #: s, how far ahead each sample is rolled out (yaml sim_time; also the plugin default)
    sim_time_s: float = Field(1.7, gt=0.0, allow_inf_nan=False)
    #: samples of the linear / angular window (yaml vx_samples / vtheta_samples); DWB adds
    #: omega = 0 when the angular window spans it, and drops the (0, 0) twist
    vx_samples: int = Field(20, gt=0, le=200)
    vtheta_samples: int = Field(20, gt=0, le=200)
    #: s over which the window reaches from the current velocity. None: sim_time_s, as
    #: Nav2's default StandardTrajectoryGenerator does; 0.05 (1 / controller_frequency)
    #: would be LimitedAccelGenerator's one-control-period window
    acceleration_time_s: float | None = Field(None, gt=0.0, allow_inf_nan=False)
    # -- kinematics (KinematicParameters; yaml values, the plugin defaults are all 0) ----
    max_vel_x: float = Field(0.26, gt=0.0, allow_inf_nan=False)  # m/s (= max_speed_xy)
    max_vel_theta: float = Field(1.0, gt=0.0, allow_inf_nan=False)  # rad/s
    acc_lim_x: float = Field(2.5, gt=0.0, allow_inf_nan=False)  # m/s^2
    decel_lim_x: float = Field(-2.5, lt=0.0, allow_inf_nan=False)  # m/s^2
    acc_lim_theta: float = Field(3.2, gt=0.0, allow_inf_nan=False)  # rad/s^2
    decel_lim_theta: float = Field(-3.2, lt=0.0, allow_inf_nan=False)  # rad/s^2
    # -- critic scales (yaml; the critics' own default scale is 1.0) --------------------
    base_obstacle_scale: float = Field(0.02, ge=0.0, allow_inf_nan=False)
    path_align_scale: float = Field(32.0, ge=0.0, allow_inf_nan=False)
    goal_align_scale: float = Field(24.0, ge=0.0, allow_inf_nan=False)
    path_dist_scale: float = Field(32.0, ge=0.0, allow_inf_nan=False)
    goal_dist_scale: float = Field(24.0, ge=0.0, allow_inf_nan=False)
    #: m, the nose point the align critics score (the critics' default, docs
    #: trajectory_critics/path_align.html; the yaml sets both to 0.1)
    path_align_forward_point_distance: float = Field(0.325, gt=0.0, allow_inf_nan=False)
    goal_align_forward_point_distance: float = Field(0.325, gt=0.0, allow_inf_nan=False)
    # -- OscillationCritic (plugin defaults) ---------------------------------------------
    #: m/s: rotation sign flips count only while |v| is at most this (x_only_threshold)
    x_only_threshold: float = Field(0.05, gt=0.0, allow_inf_nan=False)
    oscillation_reset_dist: float = Field(0.05, gt=0.0, allow_inf_nan=False)  # m
    oscillation_reset_angle: float = Field(0.2, gt=0.0, allow_inf_nan=False)  # rad
    # -- local costmap (yaml local_costmap) and plan transform (DWB prune_distance) ------
    #: m: exponential inflation beyond the footprint (yaml inflation_layer)
    inflation_radius: float = Field(0.55, gt=0.0, allow_inf_nan=False)
    cost_scaling_factor: float = Field(3.0, gt=0.0, allow_inf_nan=False)  # 1/m
    #: m: the rolling local costmap's side (yaml width / height 3); DWB passes the critics
    #: the part of the global path within half of it and within prune_distance (docs
    #: dwb-params/controller.html, 2.0) of the robot
    local_costmap_width: float = Field(3.0, gt=0.0, allow_inf_nan=False)
    prune_distance: float = Field(2.0, gt=0.0, allow_inf_nan=False)
