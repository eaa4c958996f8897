"""Every physical constant of the MuJoCo world in one frozen dataclass, each with its reason.

Scenes, the robot, the drive controller, the battery and the calibration all read `PhysicsConfig`;
no other module carries a physical literal. Values describe a ~20 kg indoor inspection robot with
two geared DC wheel motors on a 24 V bus; the battery capacity is scaled so that the
paper's abstract 0-100 units correspond to corridor-sized amounts of energy (see `joules_per_unit`).
"""

from __future__ import annotations

from dataclasses import dataclass


CALIBRATION_TRIALS = 1
"""Crossings per calibration edge state of the physical world's energy model (the shipped fit's plan)."""
CALIBRATION_SEED = 0
"""Seed of the calibration the physical world's energy model is fitted from."""


@dataclass(frozen=True)
class PhysicsConfig:
    # --- simulation ------------------------------------------------------------------------
    timestep_s: float = 0.002
    """2 ms: stiff back-EMF damping and wall contacts stay stable under implicitfast at this step."""
    control_hz: float = 50.0
    """Typical embedded motion-controller rate; 10 physics steps per control step."""
    gravity: float = 9.81
    """m/s^2, standard gravity."""

    # --- scene geometry (the layouts give positions and widths; these are shared dimensions) --
    wall_height_m: float = 0.6
    """Taller than the chassis and the range-sensor plane, low enough to see over in the viewer."""
    wall_thickness_m: float = 0.1
    """Interior partition; thick enough that no contact tunnels through it at 2 ms."""
    floor_margin_m: float = 3.0
    """Floor plane extends this far beyond the outermost room so nothing falls off the world."""
    marker_radius_m: float = 0.25
    """Node marker disc (visual only) — also the footprint of the charging pad at Safe_WP."""
    beacon_height_m: float = 1.2
    """Beacons are wall-mounted well above the range-sensor plane, so rangefinders never see them."""
    beacon_radius_m: float = 0.05
    """Visual size only (beacons are not collidable)."""

    # --- robot body --------------------------------------------------------------------------
    chassis_half_m: tuple[float, float, float] = (0.28, 0.22, 0.08)
    """Half length/width/height: a 0.56 x 0.44 m shell that covers the wheels (wheel wells), so the
    chassis box is the robot's whole collision footprint."""
    chassis_mass_kg: float = 18.0
    """Shell, battery, computer and sensors; with the wheels a 19.6 kg robot."""
    chassis_offset_x_m: float = -0.04
    """Shell centre sits 4 cm behind the axle: the caster then carries ~15 % of the weight."""
    wheel_radius_m: float = 0.10
    """20 cm tyres: step over cable ducts and floor seams."""
    wheel_half_width_m: float = 0.02
    wheel_mass_kg: float = 0.8
    """Tyre and hub; the gearbox rotor's inertia is added as armature."""
    wheel_track_m: float = 0.36
    """Distance between wheel mid-planes (wheels sit inside the 0.44 m shell)."""
    wheel_friction: float = 1.0
    """Rubber on concrete."""
    caster_radius_m: float = 0.04
    """Touches the floor exactly when the shell is level (4 cm ground clearance)."""
    caster_x_m: float = -0.24
    """Rear ball caster, condim 1 (frictionless): it carries weight but never resists motion."""
    rangefinder_angles_deg: tuple[float, ...] = (-90.0, -60.0, -35.0, -15.0, 0.0, 15.0, 35.0, 60.0, 90.0)
    """Forward fan of single-beam ToF sensors at the front bumper; ±90° beams see the corridor walls."""
    rangefinder_cutoff_m: float = 4.0
    """Beyond this a ToF beam reports nothing (-1); obstacles farther away do not matter yet."""
    scan_hz: float = 50.0
    """How often the ToF fan and the beacon detector report (wall fixes, debris mapping, sensed
    clearance, beacon fixes); wheel odometry and the wheel-speed loop always run at control_hz. Nine
    single-beam ToF sensors ranging in parallel at a 20 ms timing budget report at 50 Hz. The rate is
    localization quality, not only speed: a slower fan gives the filter fewer measurements and moves the
    robot's confidences away from those the graph world was calibrated on (measured: docs/performance.md)."""

    # --- wheel motors (MuJoCo dcmotor, quasi-static: v = iR + Ke*w, tau = Kt*i) ---------------
    motor_kt: float = 0.045
    """N*m/A at the rotor; Ke = Kt in SI units (same flux), so one constant serves both."""
    motor_resistance_ohm: float = 0.25
    """Winding resistance: copper loss i^2 R stays under ~8 % of shaft power even at the highest
    terrain cost, so energy stays close to linear in the graph cost."""
    gear_ratio: float = 40.0
    """Wheel torque constant 1.8 N*m/A; no-load wheel speed 24 V / 1.8 = 13 rad/s = 1.3 m/s."""
    rotor_inertia_kgm2: float = 3e-6
    """Reflected through the gearbox as armature J * G^2 on the wheel joint."""
    supply_voltage_v: float = 24.0
    """Battery bus; the dcmotor's control is the terminal voltage, clamped to +-24 V."""
    current_limit_a: float = 8.0
    """Driver current limit: 14 N*m per wheel, enough for the roughest corridor with margin."""
    driver_efficiency: float = 0.95
    """H-bridge conduction/switching losses between battery and motor terminals."""
    regen_efficiency: float = 0.0
    """Regeneration policy: when a motor generates (V*i < 0) the driver dumps the energy in its
    brake resistor, as on most small AGVs; 0 means braking returns nothing to the battery."""

    # --- energy -----------------------------------------------------------------------------
    hotel_power_w: float = 2.0
    """Embedded controller + encoders + ToF sensors, always on. The main computer's draw is booked
    per fallback call (its measured energy) plus this idle drain during the call's latency."""
    joules_per_unit: float = 80.0
    """Battery capacity / 100 (an 8 kJ pack scaled to the paper's abstract units). Together with the
    terrain model below it makes a clear, high-visibility corridor of graph cost c drain ~c units; it
    must exceed the smooth-floor energy of the longest edge (10 m, ~62 J) so that cost 1 is realisable."""
    floor_rolling_coeff: float = 0.012
    """Rubber wheels on smooth concrete (rooms, and the base of every corridor)."""
    nominal_drive_efficiency: float = 0.87
    """Battery-to-wheel efficiency used only to size a corridor's terrain: driver 0.95 x motor ~0.92
    at cruise (measured 0.86-0.89 over the cost range)."""
    manoeuvre_time_s: float = 1.0
    """Acceleration and braking, added to the cruise time when a corridor's terrain is sized. Turning
    at a junction is not part of an edge's cost: it depends on where the robot came from."""

    # --- charging pad at Safe_WP ----------------------------------------------------------------
    pad_power_w: float = 50.0
    """Inductive pad: power drawn from the pad while the robot sits on it."""
    pad_efficiency: float = 0.85
    wait_duration_s: float = 10.0
    """One wait_for_recovery step: (50 * 0.85 - 2) W * 10 s / 80 J ~ 5.1 units, the paper's +5."""

    # --- drive controller -----------------------------------------------------------------------
    cruise_speed_mps: float = 0.6
    """Walking pace indoors; leaves headroom below the 1.3 m/s no-load speed for terrain load."""
    slow_speed_mps: float = 0.25
    """Speed when debris is within `slow_distance_m` ahead: enough time for the range fan to map it."""
    slow_distance_m: float = 1.0
    max_accel_mps2: float = 0.8
    """Gentle enough that the wheels never slip on concrete (friction 1 x ~80 % of the weight)."""
    max_turn_rate_rps: float = 1.5
    """Turning in place: the wheels then run at 0.27 m/s, well within the motors' range."""
    heading_gain: float = 2.5
    """rad/s per rad of heading error: proportional within 0.6 rad, the rate limit beyond."""
    lookahead_m: float = 0.6
    """Pure-pursuit look-ahead: about the robot's length, so lateral corrections stay smooth."""
    align_tolerance_rad: float = 0.2
    """Turn in place first when the start heading is off by more than this."""
    turn_in_place_rad: float = 1.05
    """Driving on, a heading error beyond 60 degrees stops the robot to turn in place."""
    creep_speed_mps: float = 0.05
    """Slowest approach speed near a node; below it the robot is not 'commanded to move'."""
    settle_s: float = 0.3
    """Braking to rest at the end of a traversal, so the next one starts from a standstill."""
    arrive_tolerance_m: float = 0.08
    """A node is reached when the robot centre is this close along the corridor: well inside the
    charging pad's 0.25 m radius."""
    wheel_speed_kp: float = 0.5
    """Volts per rad/s of wheel-speed error, on top of the back-EMF feed-forward Ke*G*w_ref. Kept well
    below Ke*G (1.8): the motor settles within one control period, so a gain near it overshoots
    every period and burns energy in an accelerate/brake limit cycle."""
    wheel_speed_ki: float = 20.0
    """Volts per rad of integrated wheel-speed error: removes the droop that terrain load causes;
    the error shrinks by (1 - ki*dt/(Ke*G)) = 0.78 per control step."""
    wheel_speed_integral_limit_rad: float = 0.3
    """Anti-windup: 6 V of integral authority, several times the ~1 V the roughest terrain needs."""
    obstacle_margin_m: float = 0.08
    """Keep-out between the chassis footprint and any sensed debris point."""
    wall_inflation_m: float = 0.28
    """Lateral keep-out of the robot centre from the corridor walls (half width + 6 cm)."""
    wall_tolerance_m: float = 0.1
    """A beam hit within this of a mapped wall is the wall, not debris."""
    obstacle_cell_m: float = 0.05
    """Debris points are remembered on a 5 cm grid (bounded memory, no duplicates); also the
    lateral resolution of the weaving planner."""
    plan_slice_m: float = 0.1
    """Longitudinal resolution of the weaving planner; it shifts at most one cell per slice, i.e. a
    path slope of 0.5 (27 degrees), which the pure-pursuit tracker follows without cutting corners."""
    plan_horizon_m: float = 3.0
    """The planner looks this far ahead (about what the range fan has mapped)."""
    blocked_confirm_s: float = 1.0
    """No feasible path for this long while stopped in front of it: the corridor is blocked."""
    blocked_stop_distance_m: float = 0.25
    """Stop the robot centre this far short of the first slice it cannot occupy."""
    stuck_window_s: float = 2.5
    """Long enough to ride out a slow squeeze past a corner, short enough not to waste the battery
    pushing against debris at the current limit."""
    stuck_min_progress_m: float = 0.05
    """Less progress than this over the window while commanded to move: stuck."""
    unstick_reverse_s: float = 1.0
    """Back off 25 cm (at slow speed) before retrying."""
    unstick_attempts: int = 2
    """Back up and retry this many times before declaring the edge failed (stuck)."""
    return_unstick_attempts: int = 6
    """More patience on the way back: the route was just travelled, so it is known passable."""
    recovery_attempts: int = 2
    """Nav2-style recoveries of a failed approach (blocked / no_passage / stuck) before the edge is given
    up: back off, re-localize, clear the debris mapped ahead, re-approach. A map polluted from a
    drifted heading is rebuilt by one; the second covers a re-approach that drifts again. A real
    barrier is then seen full width on all three approaches, and is reported `blocked`."""
    recovery_backoff_m: float = 0.3
    """Shortest back-off of a recovery, Nav2's default back-up distance: frees the footprint from what it
    pressed against. The drive backs off farther when the planner needs the run-up to reach a gap on
    the other side of the corridor (see `drive_recovery.recover`)."""
    recovery_relocalize_s: float = 1.5
    """Standing still after the back-off, every beam on a wall is a fix (50 per second); a heading
    dragged off by beams on debris lying against a wall is pulled back within about a second (measured:
    12 degrees gone in 0.7 s once no beam fell on the debris)."""
    timeout_factor: float = 3.0
    timeout_margin_s: float = 15.0
    """A leg times out after factor x nominal time + margin."""

    # --- debris (partial_blockage) and barrier (blocked) ----------------------------------------
    debris_count: tuple[int, int] = (1, 3)
    """Pieces per partially blocked corridor (inclusive range; short corridors hold fewer)."""
    debris_length_m: tuple[float, float] = (0.3, 0.6)
    """Along the corridor: fallen ceiling panels, crates, a toppled cabinet."""
    debris_gap_m: tuple[float, float] = (0.75, 1.0)
    """Free width a piece leaves against the opposite wall, at its narrowest (skewed corner included).
    The weaving planner needs the robot's half width + obstacle margin + wall keep-out = 0.58 m, plus
    up to two 5 cm cells of rounding and some mapping noise: 0.75 m is passable by construction, as a
    `partial_blockage` is in the scenario format; what fails is physics (corners caught, rubble, smoke)."""
    debris_yaw_deg: float = 20.0
    """Pieces lie askew by up to this, leaving corners the robot can catch on."""
    debris_min_spacing_m: float = 2.2
    """Free length between consecutive pieces. A piece goes on the opposite wall only when the free
    length also holds the planner's 27-degree S-bend between the two gaps (2 × the lateral shift +
    the robot's length); otherwise on the same wall as the previous one."""
    rubble_apron_m: float = 0.4
    """Loose rubble extends this far before and after each piece, across the corridor."""
    rubble_factor: float = 1.25
    """Rubble multiplies the floor's resistance. The slow approach and the swerve alone add ~11 %;
    with the aprons a partially blocked corridor costs ~20-25 % more than a clear one of the same
    graph cost, close to the paper's obstacle multiplier (1.2)."""
    debris_height_m: float = 0.35
    """Above the range-sensor plane (0.12 m), below the walls."""
    debris_end_clearance_m: float = 0.4
    """Debris stays this far inside the corridor ends, so rooms stay clear for turning."""
    barrier_thickness_m: float = 0.2
    """A closed fire door / collapsed section: wall height, across the full width."""

    # --- derived ----------------------------------------------------------------------------
    @property
    def control_substeps(self) -> int:
        return round(1.0 / (self.control_hz * self.timestep_s))

    @property
    def control_dt_s(self) -> float:
        return self.control_substeps * self.timestep_s

    @property
    def scan_every_ticks(self) -> int:
        """Control ticks per scan of the range fan and the beacon detector."""
        return max(1, round(self.control_hz / self.scan_hz))

    @property
    def robot_mass_kg(self) -> float:
        return self.chassis_mass_kg + 2 * self.wheel_mass_kg

    @property
    def wheel_torque_constant(self) -> float:
        """N*m of wheel torque per ampere (Kt through the gearbox); also V per wheel rad/s."""
        return self.motor_kt * self.gear_ratio

    def nominal_base_energy_j(self, edge_length_m: float) -> float:
        """Energy of crossing an edge on smooth floor at cruise: hotel load plus floor rolling work."""
        time_s = edge_length_m / self.cruise_speed_mps + self.manoeuvre_time_s
        rolling_j = self.floor_rolling_coeff * self.robot_mass_kg * self.gravity * edge_length_m
        return self.hotel_power_w * time_s + rolling_j / self.nominal_drive_efficiency

    def terrain_force_n(self, battery_cost: float, edge_length_m: float, terrain_length_m: float) -> float:
        """Extra rolling resistance of a corridor so that crossing it nominally costs `battery_cost` units.

        The graph cost is the corridor's total resistance to travel: its terrain absorbs whatever
        share of c * joules_per_unit the smooth-floor crossing does not already spend, spread over the
        corridor's length. Costs too small for the edge length clamp to a smooth corridor.
        """
        budget_j = battery_cost * self.joules_per_unit - self.nominal_base_energy_j(edge_length_m)
        return max(0.0, budget_j * self.nominal_drive_efficiency / terrain_length_m)

    def rolling_torque_nm(self, extra_force_n: float) -> float:
        """Coulomb resistance per wheel (applied as wheel-joint frictionloss) for floor + terrain."""
        floor_n = self.floor_rolling_coeff * self.robot_mass_kg * self.gravity
        return 0.5 * (floor_n + extra_force_n) * self.wheel_radius_m


def physics_or_default(cfg: PhysicsConfig | None) -> PhysicsConfig:
    """`cfg`, or the default constants (the dataclass's field defaults) built now.

    The one place a default `PhysicsConfig` is made for a caller that passed none; nothing holds a
    default instance from import time, so a world's physics always comes from its own config.
    """
    return PhysicsConfig() if cfg is None else cfg
