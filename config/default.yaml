# autoland: every gain, threshold and constant, with where it comes from.
# A user file (autoland fly --config mine.yaml) is merged onto this one; only the keys it
# changes need to be in it. Units are SI (m, s, rad) unless a key's name says otherwise.
# "Paper" is Sani, Shoaran & Karimian (2019); "protocol" is docs/protocol.md (its numbered sections).

camera:
  # Protocol, section 4: one published bottom-camera calibration of the 640x360 stream.
  width_px: 640
  height_px: 360
  fx_px: 700.49
  fy_px: 701.65
  cx_px: 319.51
  cy_px: 218.74
  distortion: [0.01824, 0.05203, 0.00651, 0.00018, 0.0]
  calibration_file: null
  mount_offset_body_m: [0.0, 0.0, 0.0]
  mount_correction_rpy_rad: [0.0, 0.0, 0.0]

marker:
  dictionary: DICT_ARUCO_ORIGINAL  # paper, section 2: 1024 ids
  id: 586                          # paper, Figure 4f
  size_m: 0.13                     # paper, section 5: 13 x 13 cm

vision:
  # docs/vision.md has the measurements behind every choice below (autoland bench vision).
  pose_solver: ippe_square
  corner_refinement: contour_subpix  # measured on real photos (docs/vision.md): edge fit, subpix on large markers
  min_marker_distance_rate: 0.05   # measured: OpenCV 5's 0.125 loses 2-5 % beside the paper margin
  adaptive_thresh_win_size_min: 3  # OpenCV default
  adaptive_thresh_win_size_max: 23 # measured on real photos: 15 loses blurred markers OpenCV's default keeps
  adaptive_thresh_win_size_step: 10  # OpenCV default
  adaptive_thresh_constant: 7.0    # OpenCV default (measured: 4-10 alike, 10 loses at 2 m)
  min_marker_perimeter_rate: 0.03  # OpenCV default (measured: 0.02-0.06 alike up to 2 m)
  polygonal_approx_accuracy_rate: 0.03  # OpenCV default (measured: 0.02-0.05 alike)
  error_correction_rate: 1.0       # measured: ARUCO_ORIGINAL corrects 1 bit only at 1.0 (0.6: none); 100 % at 2 m, 0 false in 2000 frames
  corner_refinement_win_size: 8    # measured: height error 0.24 % at 0.2-0.5 m (5: 0.30 %), same above
  corner_refinement_max_iterations: 30  # OpenCV default (measured: 10-100 alike)
  corner_refinement_min_accuracy: 0.1   # OpenCV default (measured: 0.01-0.5 alike)
  subpix_min_cell_px: 4.0          # measured on ChArUco photos: subpix below 4-px cells tilts the pose (docs/vision.md)
  use_attitude_hint: true          # chosen: planar ambiguity resolved by navdata roll/pitch (docs/vision.md)
  attitude_hint_margin_rad: 0.0087 # 0.5 deg: below the navdata attitude's own error, keep the solver's choice
  position_tilt: imu               # docs/vision.md: lateral error 3-4x lower than the solver's tilt
  max_reprojection_error_px: 3.0   # chosen: true detections reproject under 1 px (bench)

estimator:
  # The paper's filter (eqs. 1-10, 23), delay-aware; docs/vision.md has the measurements.
  q_position: 0.1                  # paper eq. 7 (per step of eq. 4's dt)
  q_velocity: 0.3                  # paper eq. 7
  q_reference_dt_s: 0.041          # paper eq. 4: dt = 0.041 s, the step eq. 7's Q is per
  r_navdata: [0.1, 0.1, 0.05, 0.05]  # paper eq. 7: R = diag(0.1 I2, 0.05 I2) over [z vx vy vz]
  vision_lateral_std_per_m: 0.005  # autoland bench vision: p95 lateral error ~1 % of height
  vision_height_std_per_m: 0.008   # autoland bench vision: height error grows faster
  vision_min_std_m: 0.002          # chosen: corner quantisation floor
  height_mode: paper_eq23          # paper eq. 23 (the alternative "fused" is measured in docs/vision.md)
  height_weight_ultrasound: 0.7    # paper eq. 23, w1
  height_weight_vision: 0.3        # paper eq. 23, w2
  eq23_max_vision_age_s: 0.5       # chosen: an older vision height is no longer "the" vision height
  video_delay_s: 0.1               # protocol, section 3 (tum_ardrone: 75-120 ms)
  navdata_delay_s: 0.04            # protocol, section 3 (tum_ardrone: 40-70 ms)
  command_delay_s: 0.1             # protocol, section 3 (tum_ardrone: control effect 100-120 ms)
  delay_compensation: true         # chosen: late measurements fused at their capture time (docs/vision.md)
  history_s: 1.0                   # chosen: 10x the video delay
  history_max_entries: 1024        # chosen: 1 s of 200 Hz navdata plus 30 fps fixes, bounded
  gate_chi2_navdata: 18.47         # chi-square 99.9 %, 4 dof
  gate_chi2_vision: 16.27          # chi-square 99.9 %, 3 dof
  resnap_after_rejections: 5       # chosen: 1/6 s of fixes all disagreeing = dead reckoning drifted
  yaw_offset_gain: 0.2             # chosen: vision yaw noise averaged over ~5 fixes
  yaw_gate_rad: 0.35               # chosen: 20 deg, far beyond gyro drift between fixes
  marker_timeout_s: 0.5            # chosen: 15 frames at 30 fps
  initial_position_std_m: 0.5      # chosen: the operator's marker guess is rough
  initial_velocity_std_m_s: 0.1    # on the floor before takeoff
  identification:                  # docs/control.md, "Identification": the drone measured in flight
    enabled: true
    apply_video_delay: false       # measured: on, no better (tuning seed 2000, predictive: field 11/12 vs 12/12 off, harsh 1/8 vs 1/8); a replay follows it either way (frames keyed by frame number)
    update_period_s: 2.0           # chosen: a fit costs ~50 ms; the constants do not change in flight
    max_samples: 20000             # chosen: 2 min of 15 Hz navdata, 30 fps fixes and 24 Hz commands
    min_height_m: 0.25             # chosen: above the floor's ground effect (paper 4.4: 20 cm)
    loop_delay_range_s: [0.0, 0.8] # chosen: real dead time 0.1-0.35 s plus navdata 0.04-0.14 s, with margin
    relative_video_delay_range_s: [-0.1, 0.3]  # chosen: protocol section 3, video 75-240 ms minus navdata 40-140 ms (-0.07-0.2 s), with margin
    dead_time_range_s: [0.0, 0.6]  # sanity: real drones 0.1-0.35 s (shared real-flight figures)
    tilt_gain_range_rad: [0.1, 1.0]  # sanity: 12-40 deg/unit measured (0.21-0.70 rad), with margin
    tilt_time_constant_range_s: [0.03, 0.5]  # sanity: 0.10-0.20 s measured, with margin
    video_delay_range_s: [0.0, 0.45]  # sanity: protocol section 3, 75-120 ms (x2 harsh), with margin
    velocity_gain_range_m_s: [8.0, 45.0]  # sanity: K 17-25 measured, with margin
    velocity_time_constant_range_s: [0.6, 5.0]  # sanity: tau_v 1.5-2.6 s measured, with margin
    flow_scale_range: [0.6, 1.3]   # sanity: 0.75-1.03 measured, with margin
    max_delay_std_s: 0.04          # chosen: a delay known worse than this is no better than the configured one
    max_relative_std: 0.2          # chosen: the same for gains and time constants
    min_tilt_excitation_rad: 0.005 # chosen: 0.3 deg of commanded tilt, above the attitude noise
    min_video_excitation_rad: 0.00015 # measured: image motion (rad rms) the high-passed navdata tilt explains; drawn drones of tuning seeds 1001-1020 0.00036-0.0011, attitude noise alone 0.00006
    min_velocity_excitation: 0.005 # chosen: 0.3 deg of tilt
    min_flow_excitation_m: 0.03    # chosen: 3 cm moved per window, above vision's 1 cm noise
    flow_window_s: 1.5             # chosen: the flow bias (a few cm/s) costs a few cm per window
    nominal:                       # the drone the gains were tuned on (docs/simulator.md)
      tilt_gain_rad: 0.2094        # protocol: control:euler_angle_max default (12 deg per unit)
      tilt_limit_rad: 0.2094       # protocol: control:euler_angle_max default: the firmware tilts no more
      tilt_time_constant_s: 0.1    # tum_ardrone c3 = 10 /s
      velocity_gain_m_s: 17.8      # tum_ardrone c2
      velocity_time_constant_s: 1.72  # tum_ardrone 1/c1
      flow_scale: 1.0              # the simulator's default: unbiased flow
  disturbance:                     # docs/control.md, "Disturbance": wind and gusts learnt from tilt vs flow
    enabled: false                 # measured (docs/results.md, "The disturbance state"): harsh a little better, default and field final error 0.3-0.7 cm worse
    time_constant_s: 2.0           # the harsh profile's gusts (Ornstein-Uhlenbeck, 2 s); a steady wind is then learnt at ~1/2 (the integral does the rest); measured (harsh seed 1000, 6 trials): 60 s 1/6 landed, 2 s 3/6
    process_std_m_s: 0.2           # the harsh profile's gusts: std 0.2 m/s over 2 s = sqrt(2 / 2 s) 0.2 m/s per sqrt(s)
    initial_std_m_s: 0.2           # chosen: the harsh profile's gusts plus its mean wind, 0.1-0.2 m/s
    velocity_process_std_m_s2: 0.1 # chosen: the tilt model's error, a few cm/s per second
    measurement_std_m_s: 0.1       # chosen: flow noise 0.03 m/s x2.4 harsh, plus the flow scale's error
    min_height_m: 0.25             # chosen: as identification.min_height_m, above the floor's ground effect
    identified_model: true         # measured (harsh seed 1100, 12 trials): identified K, tau_v, flow scale 1/12 landed, nominal drone 0/12
    feed_forward: true             # chosen: the strategies cancel it when it is enabled
    feed_forward_gain: 1.0         # chosen: the whole of it
control:
  # Outputs are fractions of the drone's maxima (PCMD values), as the paper's drivers send them.
  strategy: slicing                # paper, section 4.2 (slicing | pid | predictive | px4 | ardupilot)
  climb_height_m: 1.3              # paper, section 5.2
  marker_guess_m: [1.0, 0.0]       # paper, Table 1 note: start 1 m from the marker
  # PID gains of the paper; output_limit and integral_limit (anti-windup) are ours.
  approach: {kp: 0.4, ki: 0.001, kd: 0.01, output_limit: 0.25, integral_limit: 0.1}  # paper eq. 21
  yaw: {kp: 0.5, ki: 0.001, kd: 0.001, output_limit: 0.8, integral_limit: 0.1}      # paper eq. 27
  descent: {kp: 0.5, ki: 0.01, kd: 0.001, output_limit: 0.5, integral_limit: 0.1}   # paper eq. 29
  cut_height_m: 0.15               # paper, section 4.4
  touchdown: cut                   # paper, section 4.4: motors off (or land: the drone's own)
  command_delay_s: 0.1             # protocol, section 3 (tum_ardrone: control effect 100-120 ms)
  yaw_target_rad: 0.0              # paper eq. 25: nose along the marker's x_G axis
  descent_target_m: 0.0            # paper eq. 28: descend towards the floor
  phases:                          # Figures 8-9; timeouts and tolerances are ours
    takeoff_timeout_s: 10.0        # the drone's own takeoff takes about 4 s
    climb_tolerance_m: 0.08
    climb_timeout_s: 10.0
    approach_timeout_s: 20.0
    approach_arrival_radius_m: 0.15
    acquire_fixes: 2
    acquire_timeout_s: 4.0
    still_speed_m_s: 0.05          # paper, section 5.2: "speed declined to almost zero"
    still_dwell_s: 0.15
    still_window_s: 0.4            # measured: flow noise 0.03 m/s per 15 Hz sample -> 0.013 m/s
    centre_radius_m: 0.02          # ours: under the paper's 2.9 cm mean error (Table 1)
    precision_height_m: 0.55       # slicing re-centres here before the blind part
    radius_height_exponent: 1.0    # measured (docs/control.md): vision's lateral error vs height
    centre_timeout_s: 30.0
    align_tolerance_rad: 0.05      # 3 degrees
    align_timeout_s: 15.0
    valid_region_fraction: [0.5, 0.5]  # paper Figure 7: central half of the image
    descent_hold_radius_m: 0.03
    recentre_radius_m: 0.06
    blind_height_m: 0.30           # measured (docs/control.md): the marker fits down to ~0.3 m when centred;
                                   # lost lower than precision_height_m while centred also goes on blind
    blind_early_radius_m: 0.06     # = recentre_radius_m: lost below 0.55 m this close goes on blind
    blind_descent_command: 0.4     # 0.28 m/s: 0.35 m to the cut in under a second
    precision_descent_command: 0.35  # slicing and pid (predictive has its own); measured (docs/control.md): predictive seed 1000, 40 trials: 0.2 2.41 cm 9.94 s (before the observer); 0.25 1.63 cm 9.52 s; 0.35 1.58 cm 9.37 s
    vertical_brake: 1.0            # gaz per m/s of vertical speed while centring
    level_below_m: 0.2             # paper, section 4.4: near-ground effect below 20 cm
    level_keeps_trim: true         # measured (docs/control.md): dropping the trim at 20 cm pushed the drone cm/s; kept: 3 of 40 trials 0.5-0.9 cm closer
    descend_stall_s: 8.0           # chosen: DESCEND that has not sunk 2 cm in 8 s re-centres
    descend_progress_m: 0.02       # chosen: the height lost that counts as progress (2 cm, above the ultrasound noise)
    touchdown_timeout_s: 3.0
    landed_timeout_s: 3.0
    mission_timeout_s: 120.0
  slicing:                         # paper eqs. 22 and 24, Figure 6; gains are ours (unpublished)
    kp: 1.8                        # eq. 22, command per metre: a slice covers ~80 % of the error
    kpt: 3.0                       # eq. 24, seconds per metre (measured: d = 1.56 f T^1.35 m)
    min_command: 0.02
    max_command: 0.25
    min_move_s: 0.4
    max_move_s: 1.0
    axis_tolerance_m: 0.01
    measure_fixes: 6               # fixed by a line in the still part of the halt
    drift_horizon_s: 1.5           # ours: a halt lasts ~1.5 s; the own hover drifts meanwhile
    max_drift_m_s: 0.1
    halt_timeout_s: 4.0
    descent_kp: 0.5                # eq. 22's proportional law while descending, plus damping
    descent_kd: 0.5
    descent_limit: 0.1
    descent_ki: 0.25               # chosen: wind trim, ki/kp = 0.5 /s
    trim_limit: 0.06               # chosen: a 10 cm/s draught needs ~0.03 (sin(0.03 * 12 deg) * 17.8 m/s)
    trim_zone_m: 0.1               # chosen: the wind trim integrates only within 10 cm of the marker
    active_halt: true              # measured: the own hover drifts 5-6 cm/s in a draught and loses the marker low down
    halt_kv: 0.6                   # chosen: ~ the own hover's brake (2.5 / 17.8 m/s per sin 12 deg)
    halt_ki: 0.3                   # chosen: trim learnt in ~2 s
    halt_settle_s: 0.5             # measured: braking a slice's momentum takes ~0.5 s
  pid:                             # the Figure 12 baseline: the approach PID kept on vision
    gains: {kp: 0.4, ki: 0.001, kd: 0.01, output_limit: 0.4, integral_limit: 0.1}  # paper eq. 21
  predictive:                      # ours: PD on the delay-compensated prediction
    # With the identified model (v' = (3.73 u - v) / 1.72 s, docs/simulator.md) kp 1.0 and
    # kd 1.1 give a critically damped loop of natural frequency 1.5 rad/s.
    kp: 1.0
    kd: 1.1
    ki: 0.5                        # the residual offset the velocity-bias observer leaves
    integral_limit: 0.05
    output_limit: 0.5
    lookahead_s: 0.1
    velocity_time_constant_s: 0.3  # measured (seed 1000, 40 trials): 0 2.44 cm, 0.15 2.12 cm, 0.3 1.75 cm, 0.5 1.92 cm, 0.8 2.16 cm
    velocity_model: [3.73, 1.72]   # docs/simulator.md: tum_ardrone c2 sin(12 deg) = 3.73 m/s, 1/c1 = 1.72 s
    disturbance_time_constant_s: 2.0  # measured (seed 1000, 40 trials): 0 1.75 cm 9.59 s, 2 s 1.73 cm 9.56 s; seed 2000 trial 38 (5 cm/s draught) 6.8 -> 6.3 cm
    integral_zone: 1.0             # measured (seed 2000, 80 trials): 2 (twice the hold radius) 97.5 %, 2.01 cm vs 1: 97.5 %, 1.96 cm
    disturbance_feed_forward: false  # measured, on vs off: seed 2000 (80) 100 % 1.89 cm 9.19 s vs 98.8 % 1.83 cm 9.25 s; seed 3000 (80) 97.5 % 1.70 cm 9.06 s vs 98.8 % 1.68 cm 9.12 s: no gain
    precision_radii_m: [0.02, 0.03]  # = phases' centre / hold radii (measured: 1 / 1.5 cm was worse, 92.5 %, 2.69 cm)
    blind_position_time_constant_s: 2.0  # measured (seed 1000, 40 trials, with the observer): 0.5 1.73 cm, 1 1.67, 2 1.63, 5 1.61 cm, time equal
    descent_target_m: -0.5
    descent_limit: 0.9              # measured (docs/control.md, "Descent speed"): 0.7 -> 0.9 with precision_descent_command 0.35 -> 0.45, 0.2 s faster, error equal
    precision_descent_command: 0.45 # as phases.precision_descent_command, predictive's own (docs/control.md, "Descent speed")
    descend_yaw_tolerance_rad: 0.35  # 20 deg: the rest is aligned while descending
    yaw: {kp: 1.5, ki: 0.0, kd: 0.05, output_limit: 1.0, integral_limit: 0.0}  # tau 0.4 s vs eq. 27's 1.15 s
    approach_limit: 0.35
    lost_high_height_m: 0.42
    lost_high_radius_m: 0.03
    lost_high_recover_s: 2.5
    lost_high_climb_command: 0.3
  adaptation:                      # docs/control.md, "Identification": our strategies on the identified drone
    enabled: true
    command_scale_range: [0.25, 2.0]  # sanity: real tilt gains 12-40 deg/unit against the nominal 12
    max_extra_delay_s: 0.4         # sanity: real dead time up to 0.35 s against the nominal 0.1 s, lag 0.2 vs 0.1 s
    velocity_gain_ratio_range: [0.7, 1.5]  # sanity: K 17-25 measured against the nominal 17.8
    schedule_gains: true           # docs/control.md, "Identification": margins over the spread
    approach_velocity_gain: 0.5    # chosen: about the own hover's brake (docs/control.md, "Identification")
    approach_speed_m_s: 0.3        # chosen: stops within ~0.15 m at 0.5 m/s^2 plus 0.4 s of delay, inside the view
    approach_time_constant_s: 1.2  # chosen: the setpoint slows from 0.36 m out
    min_gain_factor: 0.9           # measured (docs/control.md, "Identification"): 0.75 centred 1 s slower; 0.5 left offsets
    excitation: true               # measured (docs/control.md): the climb's commands are too small to identify the gain
    excitation_command: 0.05       # chosen: 0.6 deg on the nominal drone, 2 deg at 40 deg/unit (moves ~3 cm)
    excitation_step_s: 0.5         # chosen: longer than the 0.45 s of the slowest loop delay
    excitation_steps: 4            # roll +, roll -, pitch +, pitch -: each axis comes back to rest
    excitation_settle_s: 0.5       # chosen: the last step's response seen before the fit
  failsafe:
    marker_lost_s: 0.5
    hold_s: 1.0
    hold_mode: steer               # measured (docs/control.md, "Identification"): the own hover drifts with gusts
    hold_climb_m: 0.2              # chosen: +15 % of view at 1.3 m, before REACQUIRE's 0.5 m
    search_radius_m: 0.4           # chosen: the view at 1.8 m is +-0.65 m: neighbouring looks overlap
    search_dwell_s: 1.2            # chosen: 0.4 m at the approach's 0.3 m/s, and a look
    reacquire_climb_m: 0.5
    reacquire_max_height_m: 2.5
    reacquire_timeout_s: 6.0
    max_retries: 2
    link_lost_s: 0.5               # chosen: no navdata for 0.5 s (docs/control.md, failure table)
    link_lost_timeout_s: 5.0       # the drone's own com watchdog lands it after 2 s (protocol, section 1)
    battery_land_pct: 15.0         # below this: land where it is
    emergency_s: 1.0
  evidence:                        # docs/control.md, "Evidence": navdata physics, touchdown, crash, obedience
    max_vertical_accel_m_s2: 15.0  # chosen: free fall (9.81) plus the estimate's lag
    height_noise_m: 0.15           # chosen: ultrasound 1 cm, x3 near the floor, x2.4 in the harsh profile, 2 samples
    max_attitude_rate_rad_s: 10.0  # chosen: well above any tilt or turn the firmware flies
    attitude_noise_rad: 0.1
    max_accel_m_s2: 20.0           # chosen: 2 g of optical-flow velocity change
    velocity_noise_m_s: 0.5        # chosen: flow noise 0.03 m/s, x3 near the floor, x2.4 harsh, many sigma
    confirm_margin_m: 0.05         # measured (docs/control.md): 0 (two readings below the cut) 1.69 cm predictive, 0.05 1.63, 0.1 1.60; 0.1 lets a 5 cm glitch cut at 0.22 m
    ground_effect_height_m: 0.3    # chosen: the zone the last readings must all lie in (paper 4.4: 20 cm)
    ground_effect_window_s: 0.2
    max_descent_speed_m_s: 1.0     # chosen: control_vz_max 0.7 m/s plus margin
    vision_margin_m: 0.1           # chosen: vision's height error at 0.3 m is a few cm
    fall_speed_m_s: 1.2            # chosen: faster than any commanded descent
    fall_drop_m: 0.3               # chosen: twice the cut height: a cut at 15 cm drops 15 cm
    crash_height_m: 0.4            # chosen: "landed" reported this high is no landing
    disobey_s: 1.0                 # chosen: the vertical lag is 0.71 s
    disobey_m: 0.3                 # chosen: an overshoot of the 1.3 m climb is ~8 cm
    disobey_gaz: 0.1
    land_follow_s: 1.5             # chosen: the firmware answers a LAND within a few navdata
    takeoff_follow_s: 3.0          # chosen: spin-up included
    lost_control_timeout_s: 10.0
  limits:                          # the flight envelope, checked every step: a breach lands (0 = off)
    enabled: true
    max_height_m: 2.8              # chosen: above failsafe.reacquire_max_height_m 2.5 m, below sim altitude_max_m 3 m
    max_distance_m: 3.0            # chosen: 3x the 1 m approach (paper, Table 1 note), from the takeoff point
    max_flight_s: 150.0            # chosen: mission_timeout_s 120 s plus 30 s to land; ~1/5 of a 12 min battery
    min_battery_pct: 10.0          # chosen: below failsafe.battery_land_pct 15 %, lands even while descending
    min_navdata_hz: 2.0            # chosen: 1/7 of the 15 Hz demo rate (protocol, section 2); 15 % loss is 12.8 Hz
    min_video_fps: 2.0             # chosen: 1/15 of the 30 fps stream (protocol, section 3); a 2.5 s stall keeps 7 fps at 15 fps
    link_window_s: 5.0             # chosen: the rates over 5 s, longer than the 2 s video reconnect (link.video_silence_timeout_s)
  operator:                        # the keys of `autoland fly` on a terminal (README, "A real drone")
    nudge_command: 0.1             # chosen: 10 % of the maxima, ~0.4 m/s after 1 s (docs/simulator.md model)
    nudge_s: 0.3                   # chosen: one key press moves a few cm
  outcome:                         # "on the marker", for fly (its estimate) and trials (the truth) alike
    on_marker_error_m: 0.05        # chosen: landed on the marker with final error <= 5 cm ...
    on_marker_yaw_deg: 5.0         # ... and yaw error <= 5 deg
    reset_attempts: 3              # chosen: each waits phases.landed_timeout_s; 2 of ~16 loaded flights needed a 2nd
  # Baselines beside ours: the published precision landings, their defaults.
  px4:                             # PX4 navigator PrecLand (precland.cpp, precland_params.c)
    hacc_rad_m: 0.2                # PLD_HACC_RAD: descend once this close on each axis ...
    hacc_dwell_s: 2.0              # ... for 2 s (precland.cpp, run_state_horizontal_approach)
    final_approach_alt_m: 0.1      # PLD_FAPPR_ALT
    target_timeout_s: 5.0          # PLD_BTOUT
    land_speed_m_s: 0.7            # MPC_LAND_SPEED
    xy_p: 0.95                     # MPC_XY_P
    xy_vel_p: 1.8                  # MPC_XY_VEL_P_ACC
    xy_vel_max_m_s: 5.0            # MPC_XY_CRUISE
    drone: {tilt_max_rad: 0.4712, vz_max_m_s: 0.86, gravity_m_s2: 9.81}  # the real drone: tilt and climb per unit command (sim.dynamics defaults)
  ardupilot:                       # ArduCopter LAND mode with PLND (mode.cpp, AC_PrecLand.cpp)
    land_speed_m_s: 0.5            # LAND_SPEED 50 cm/s
    xy_dist_max_m: 2.5             # PLND_XY_DIST_MAX
    slow_alt_min_m: 0.35           # mode.cpp land_run_vertical_control: slow-down band 35 cm ...
    slow_alt_max_m: 2.0            # ... to 2 m (rangefinder)
    acceptable_error_m: 0.15       # mode.cpp precland_acceptable_error_cm
    min_descent_speed_m_s: 0.1     # mode.cpp precland_min_descent_speed_cms
    target_timeout_s: 2.0          # AC_PrecLand LANDING_TARGET_TIMEOUT_MS
    retry_timeout_s: 4.0           # PLND_TIMEOUT
    retry_alt_min_m: 0.75          # PLND_ALT_MIN
    pos_p: 1.0                     # PSC_POSXY_P
    vel_p: 2.0                     # PSC_VELXY_P (Copter 4.x)
    vel_max_m_s: 10.0              # WPNAV_SPEED 1000 cm/s: no limit at these offsets
    drone: {tilt_max_rad: 0.4712, vz_max_m_s: 0.86, gravity_m_s2: 9.81}  # the real drone: tilt and climb per unit command (sim.dynamics defaults)
  velocity_bias:                   # ours: the optical flow's bias (a few cm/s) learnt against vision
    enabled: true
    window_s: 0.5
    time_constant_s: 1.5
    max_m_s: 0.15

station:
  control_period_s: 0.041          # paper eq. 4: dt = 0.041 s (24 Hz, Table 1)
  control_trigger: frame           # chosen: step on each vision result (p95 frame->PCMD 41 -> ~5 ms measured, docs/results.md); `period`: the paper's fixed rate
  status_tty_period_s: 0.2         # chosen: a live line 5 times a second
  status_plain_period_s: 2.0       # chosen: a log or pipe gets one line every 2 s
  preflight_min_battery_pct: 30.0  # chosen: a landing from 1.3 m needs ~1 min of a ~12 min pack
  preflight_video_timeout_s: 3.0   # chosen: the first IDR arrives within 0.5 s (15-frame GOP)
  dry_run_s: 5.0                   # chosen: long enough to see the status line settle
  run_margin_s: 20.0               # chosen: after control.phases.mission_timeout_s
  lockstep_world_step_s: 0.005     # chosen: 8 world steps per control period
  lockstep_frame_stride: 1         # every camera frame through the vision, as in real time
  lockstep_h264: false             # optional H.264 round trip (libx264 + the link's decoder)
  lockstep_vision_latency_s: 0.01  # measured detect + pose time per frame (docs/control.md)
  wrong_marker_frames: 15          # chosen: half a second at 30 fps of another id and never ours: stop searching

sim:
  euler_angle_max_rad: 0.2094      # protocol: control:euler_angle_max default (12 deg)
  control_vz_max_m_s: 0.7          # protocol: control:control_vz_max default 700 mm/s
  control_yaw_rad_s: 1.745         # protocol: control:control_yaw default 100 deg/s
  camera_fps: 30.0                 # protocol, section 3
  # docs/simulator.md states the model these constants feed and where each comes from.
  # Real figures: the shared real-flight page (UFV open-loop PCMD runs with OptiTrack, TUD navdata
  # with OptiTrack, tum_ardrone, the Escobar-Sanabria & Mosterman Simulink kit, ASU); each key's
  # real figure and source is in the table of docs/simulator.md.
  dynamics:
    tilt_gain_rad_per_unit: 0.4712 # 27 deg/unit, small commands: median of UFV 38.6 (pitch 36.7, roll 40.5), tum 24, kit 19.5 (23/16), ASU 30 (25-35)
    tilt_time_constant_s: 0.17     # UFV 0.16 pitch / 0.20 roll, tum 0.14: their mean
    command_dead_time_s: 0.1       # firmware part; with scenario.command_delay_s 0.1 the whole is 0.2 s (kit 0.26, tum 0.10, UFV fastest 0.08-0.12)
    velocity_time_constant_s: 2.2  # UFV tau_v 2.0-2.6 s (tum 1/c1 1.72 s)
    velocity_per_sin_tilt_m_s: 22.0  # UFV K 22-25 (tum c2 17.5 as it runs); K / tau_v = 10 m/s^2 ~ g as in both
    yaw_rate_time_constant_s: 0.1  # UFV ~0.05 s starting, 0.20 s stopping; tum 1/c5 0.1 s
    climb_rate_per_gaz_m_s: 0.86   # UFV 0.86 m/s (up 0.83, down 0.88); kit 0.885 (at control_vz_max 0.7 assumed)
    vertical_time_constant_s: 0.2  # UFV 0.20 s on / 0.25 s off; kit 0.17 s
    hover_brake_time_constant_s: 0.68  # ASU median 0.68 s (0.38-1.15)
    max_substep_s: 0.005           # chosen: 200 Hz, the firmware's full-navdata rate
  flight:
    takeoff_spinup_s: 1.0          # estimate: motors spin up before the AR.Drone leaves the floor
    takeoff_height_m: 1.0          # estimate: the firmware's takeoff climbs to about 1 m
    takeoff_climb_speed_m_s: 0.6   # estimate: ~2 s from floor to 1 m
    land_descent_speed_m_s: 0.4    # estimate: the firmware's own landing
    altitude_min_m: 0.05           # SDK control:altitude_min default 50 mm (assumed, not in docs/protocol.md)
    altitude_max_m: 3.0            # protocol: control:altitude_max default 3000 mm
    altitude_hold_gain_1_s: 1.2    # UFV release: overshoot ~0.45 s x speed, about half back within 1.8 s (docs/simulator.md)
    ground_effect_height_m: 0.2    # paper, section 4.4: near-ground effect below 20 cm
    ground_effect_lift_m_s: 0.25   # chosen: descent slowed by this much on the floor itself
    ground_effect_turbulence_m_s_sqrt_s: 0.1  # chosen: random slip near the floor (cm at takeoff)
    gravity_m_s2: 9.81
  sensors:
    flow_noise_m_s: 0.03           # chosen, ~ paper eq. 7 R_velocity 0.05 (m/s)^2 is a looser bound
    flow_bias_m_s: 0.005           # TUD: bias < 0.5 cm/s
    flow_bias_walk_m_s_sqrt_s: 0.003  # chosen
    flow_scale: 0.81               # TUD: scale 0.77 (x) / 0.85 (y), 3 s odometry median 0.81
    flow_scale_error: 0.05         # TUD: x / y 0.77 / 0.85 = 0.81 +- 5 % (the per-flight, per-axis spread)
    height_noise_m: 0.0075         # TUD residual 7.5 mm (10.9 mm in another flight)
    height_lag_s: 0.055            # TUD lag 45-70 ms
    height_outlier_fraction: 0.013 # TUD: 1.3 % of the readings beyond 5 sigma
    height_outlier_m: 0.06         # chosen: beyond TUD's 5 sigma (37 mm); the page gives no size
    ground_effect_noise_factor: 3.0  # paper, section 4.4 and its ref. 17: wrong readings near the floor
    attitude_noise_rad: 0.001      # chosen: 0.06 deg
    yaw_noise_rad: 0.002           # chosen
    yaw_drift_rad_s: 0.0026        # TUD 0.15 deg/s
    yaw_drift_offset_rad_s: 0.0    # none known; the field trials profile sets one per drone
    trim_error_rad: 0.003          # chosen: level error before AT*FTRIM
    battery_flying_drain_pct_s: 0.139  # 100 % in 12 min, Parrot's quoted AR.Drone 2.0 flight time
    battery_idle_drain_pct_s: 0.005    # chosen
    battery_low_pct: 20.0          # estimate: low-battery alert threshold
  render:
    detail: sensor                 # protocol, section 3: 320x240 sensor upscaled into 640x360
    blur_sigma_px: 0.7             # chosen: the soft bottom camera
    noise_std: 2.5                 # chosen: gray levels
    vignetting: 0.15               # chosen
    floor_mean: 120.0              # chosen
    floor_contrast: 8.0            # chosen: low contrast, never marker-like (tests/test_sim_render.py)
    floor_texel_m: 0.005           # chosen: 5 mm texture detail
    floor_tile_px: 1024            # chosen: the floor repeats every 5.12 m
    floor_seed: 7
    marker_border_m: 0.04          # chosen: white paper around the 13 cm square (21 cm sheet, A4 width)
    marker_white: 215.0            # chosen
    marker_black: 35.0             # chosen
    # The camera's degradations (docs/vision.md, "A camera like the drone's").
    exposure_s: 0.008              # chosen: half the 16.7 ms frame of the 60 fps bottom sensor (Parrot: QVGA 60 fps)
    defocus_focus_distance_m: 1.0  # chosen: a fixed-focus lens set for the 0.5-2 m the drone flies at
    defocus_sigma_px_per_diopter: 0.4  # chosen: sigma 0.9 px more at 0.3 m, 0.2 px at 2 m (thin lens: ~|1/d - 1/f|)
    light_level: 1.0               # chosen: lit as the exposure expects; lower = dimmer (auto gain, more noise)
    full_well_electrons: 4000.0    # chosen: a small-pixel CMOS (datasheets of 2-3 um pixels: 4-10 ke-)
    auto_gain_max: 8.0             # chosen: 18 dB of analogue gain
    gamma: 2.2                     # chosen: the sRGB-like curve sensors apply
    video_bitrate_kbps: 1000       # chosen within the SDK's video:max_bitrate (4000 kbps in ardrone_autonomy)
  board:                           # autoland calibrate --sim: a board held under the bottom camera (docs/vision.md)
    kind: none                     # none (the floor and the marker), charuco or chessboard; autoland sim --board
    squares: [7, 5]                # chosen: OpenCV's ChArUco tutorial board, columns x rows of squares
    square_size_m: 0.04            # chosen: a 28 x 20 cm board, A4
    marker_size_m: 0.03            # chosen: 3/4 of the square, OpenCV's tutorial ratio
    dictionary: DICT_4X4_50        # OpenCV's ChArUco tutorial
    hold_frames: 15                # chosen: half a second per pose at 30 fps
    background: 120.0              # chosen: as floor_mean
    white: 215.0                   # chosen: as marker_white
    black: 35.0                    # chosen: as marker_black
    noise_std: 2.5                 # chosen: as render.noise_std
  scenario:
    start_position_g_m: [0.0, -1.0, 0.0]  # paper, Table 1 note: 1 m from the marker ...
    start_yaw_rad: 1.5708          # ... at 90 deg to it: the marker is 1 m ahead of the nose
    reported_yaw_at_start_rad: 0.0 # the drone's heading reads 0 at takeoff
    start_battery_pct: 100.0
    command_delay_s: 0.1           # protocol, section 3 (tum_ardrone: control effect 100-120 ms)
    navdata_delay_s: 0.04          # protocol, section 3 (tum_ardrone: 40-70 ms)
    video_delay_s: 0.1             # protocol, section 3 (tum_ardrone: 75-120 ms)
    noise_scale: 1.0
    wind_mean_g_m_s: [0.0, 0.0]    # indoors: no wind unless a trial sets it
    gust_std_m_s: 0.0
    gust_time_constant_s: 2.0      # chosen

link:
  host: 192.168.1.1                # protocol: the drone is the Wi-Fi access point
  at_port: 5556                    # protocol, port table
  navdata_port: 5554
  video_port: 5555
  control_port: 5559               # protocol, port table: the config file after AT*CTRL=seq,4,0
  at_interval_s: 0.03              # protocol, section 1: every 20-30 ms (most drivers 30 ms)
  navdata_wake_after_s: 0.1        # protocol, section 2: re-send the wake-up after ~100 ms of silence
  navdata_sequence_window: 10000   # chosen: 50 s of full navdata lost at once; beyond it a packet is suspicious
  navdata_resync_count: 3          # chosen: 3 suspicious packets in a row, in order = a new numbering
  link_lost_s: 1.0                 # chosen: no navdata for 1 s = link lost, REF takeoff bit cleared (land)
  navdata_demo: true               # protocol, section 2: demo mode ~15 Hz
  config_ack_timeout_s: 0.5        # protocol, section 1: time out ~0.5-1 s and retry
  config_retries: 4                # chosen
  ctrl_ack_interval_s: 0.05        # protocol, section 1: CTRL 5 repeatedly (~50 ms)
  config_ids: null                 # protocol, section 1: default session, no CONFIG_IDS
  connect_timeout_s: 5.0           # chosen: first navdata and the demo handshake
  takeoff_timeout_s: 10.0          # chosen: the AR.Drone takes ~3-5 s to climb to hover
  land_timeout_s: 15.0             # chosen: descent from 3 m at the firmware's landing speed
  emergency_timeout_s: 2.0         # chosen
  video_connect_timeout_s: 2.0     # chosen
  video_reconnect_delay_s: 0.2     # chosen: a dropped stream is back well within 1 s
  video_silence_timeout_s: 2.0     # chosen: no byte for 2 s = dead connection, reconnect
  video_max_pending_frames: 30     # chosen: 1 s at 30 fps before frames are dropped whole
  video_max_payload_bytes: 1048576 # chosen: far above a 640x360 IDR (~20-60 KiB)
  # The configuration file on TCP 5559 (protocol, section 1, "Config file"): read back at preflight.
  config_read_timeout_s: 3.0       # chosen: a dump (~5 KiB) arrives within a few hundred ms
  config_read_retry_s: 0.5         # chosen: AT*CTRL=seq,4,0 again if nothing came (UDP may lose it)
  config_read_idle_s: 0.3          # chosen: a real drone's dump ends with silence, not a marker
  config_read_max_bytes: 65536     # chosen: ~13 times a real dump
  drone:                           # written at preflight (AT*CONFIG) and read back; a difference refuses the flight
    euler_angle_max_rad: 0.2094    # protocol: control:euler_angle_max default (12 deg); control's gains assume it
    control_vz_max_m_s: 0.7        # protocol: control:control_vz_max default 700 mm/s
    control_yaw_rad_s: 1.745       # protocol: control:control_yaw default 100 deg/s
    outdoor: false                 # indoors (paper, section 5): the firmware's indoor tuning
    flight_without_shell: false    # the indoor hull is on

server:
  host: 127.0.0.1                  # loopback: `autoland sim --host 0.0.0.0` to serve a network
  at_port: 5556                    # protocol, port table (0 = ephemeral)
  navdata_port: 5554
  video_port: 5555
  control_port: 5559               # protocol, port table: the config file after AT*CTRL=seq,4,0
  world_step_s: 0.005              # chosen: 200 Hz, the full-navdata rate
  max_catch_up_s: 0.25             # chosen
  navdata_bootstrap_hz: 15.0       # protocol, section 2 (bootstrap rate undocumented: the demo rate)
  navdata_demo_hz: 15.0            # protocol, section 2: demo mode ~15 Hz
  navdata_full_hz: 200.0           # protocol, section 2: navdata_demo FALSE ~200 Hz
  navdata_options_default: 65537   # protocol, section 2: demo mode's default DEMO | VISION_DETECT (bits 0, 16); full mode: tags 0-27
  com_watchdog_flag_after_s: 0.05  # protocol, section 1: >50 ms of silence sets state bit 30
  com_watchdog_s: 2.0              # protocol, section 1: general:com_watchdog 2 s, then hover
  lost_com_land_after_s: 1.0       # chosen: hover 1 s more, then land (firmware value undocumented)
  video_channel_default: 0         # protocol, section 3: 0 = front (the firmware's default)
  video_fps: 30.0                  # protocol, section 3
  video_gop: 15                    # protocol, section 3: an IDR every 15 frames
  video_client_queue_frames: 30    # chosen: 1 s of video queued per client, then drop to an IDR
  faults:                          # all off; tests and `autoland sim --config` turn them on
    seed: 0
    navdata_loss: 0.0
    at_loss: 0.0
    navdata_latency_s: 0.0
    navdata_jitter_s: 0.0
    video_latency_s: 0.0
    video_jitter_s: 0.0
    video_stall_every_s: 0.0
    video_stall_s: 0.0
    video_drop_every_s: 0.0
    altitude_glitch_every_s: 0.0   # ultrasound: one reading every this many s (0 = never) ...
    altitude_glitch_m: 0.0         # ... reports this altitude instead (a spurious echo)
    restart_at_s: 0.0              # the drone reboots this long after the server started (0 = never) ...
    restart_downtime_s: 3.0        # ... and is silent this long (chosen; a real reboot takes longer)

record:
  enabled: true                    # chosen: every flight is recorded unless --no-record
  directory: flights               # relative to the working directory
  queue_max_messages: 20000        # ~20 s of 200 Hz navdata + 30 fps video + derived; measured: docs/recording.md
  chunk_size_bytes: 262144         # MCAP chunk; zstd compresses per chunk
  flush_interval_s: 1.0            # a killed process loses at most ~1 s of flight
  compression: zstd                # zstd | lz4 | none (mcap's own choices)
  max_chunk_bytes: 33554432        # reading: 32 MiB, 128 times chunk_size_bytes; a chunk declaring more is skipped
  foxglove_channels: true          # chosen: video, annotations, 3D and log in Foxglove's schemas (docs/recording.md)
  foxglove_live_backlog: 1024      # foxglove-sdk's default per-client backlog; the oldest is dropped past it

trials:
  # `autoland trials`: seeded lock-step landings; each trial draws every value below
  # uniformly in its [low, high] range. docs/results.md has the figures these produce.
  strategies: [slicing, pid, predictive, px4, ardupilot]
  profiles:
    default:                       # the paper's conditions (Table 1 note) and the AR.Drone's own
      start_distance_m: [0.95, 1.05]   # paper: 1 m from the marker; placed by hand, +-5 cm
      start_bearing_rad: [-0.0873, 0.0873]  # marker straight ahead of the nose, +-5 deg by hand
      start_heading_rad: [-3.1416, 3.1416]  # the IMU's heading reading at takeoff is arbitrary
      marker_yaw_rad: [1.4835, 1.6581] # paper: the drone at 90 deg to the marker, +-5 deg
      noise_scale: [0.8, 1.2]          # sim.sensors noise and bias stds (chosen) +-20 %
      image_noise_scale: [0.8, 1.2]    # sim.render.noise_std +-20 %
      command_delay_s: [0.1, 0.12]     # protocol, section 3 (tum_ardrone: control effect 100-120 ms)
      navdata_delay_s: [0.04, 0.07]    # protocol, section 3 (tum_ardrone: 40-70 ms)
      video_delay_s: [0.075, 0.12]     # protocol, section 3 (tum_ardrone: 75-120 ms)
      command_jitter_s: [0.0, 0.01]    # chosen: Wi-Fi, a few ms per datagram
      navdata_jitter_s: [0.0, 0.01]    # chosen
      video_jitter_s: [0.0, 0.01]      # chosen: under the 33 ms frame period (TCP keeps order)
      wind_speed_m_s: [0.0, 0.1]       # indoors (paper): draughts only
      gust_std_m_s: [0.0, 0.0]         # indoors: no gusts
      focal_error: [-0.01, 0.01]       # chosen: a published calibration reused on another unit
      principal_point_error_px: [-3.0, 3.0]  # chosen
      mount_tilt_error_rad: [-0.0087, 0.0087]  # chosen: +-0.5 deg camera mounting
      marker_size_error: [-0.01, 0.01] # chosen: printer scaling, +-1.3 mm on 13 cm
    field:                         # the default's conditions flown by drones drawn over the real spread (docs/simulator.md)
      start_distance_m: [0.95, 1.05]
      start_bearing_rad: [-0.0873, 0.0873]
      start_heading_rad: [-3.1416, 3.1416]
      marker_yaw_rad: [1.4835, 1.6581]
      noise_scale: [0.8, 1.2]
      image_noise_scale: [0.8, 1.2]
      command_delay_s: [0.1, 0.12]
      navdata_delay_s: [0.04, 0.07]
      video_delay_s: [0.075, 0.12]
      command_jitter_s: [0.0, 0.01]
      navdata_jitter_s: [0.0, 0.01]
      video_jitter_s: [0.0, 0.01]
      wind_speed_m_s: [0.0, 0.1]
      gust_std_m_s: [0.0, 0.0]
      focal_error: [-0.01, 0.01]
      principal_point_error_px: [-3.0, 3.0]
      mount_tilt_error_rad: [-0.0087, 0.0087]
      marker_size_error: [-0.01, 0.01]
      tilt_gain_rad_per_unit: [0.2094, 0.6981]  # 12-40 deg/unit: kit roll 16, tum 24, ASU 25-35, UFV 36.7-40.5 (12: the protocol's linear euler_angle_max)
      tilt_time_constant_s: [0.1, 0.2]          # tum 0.14, UFV 0.16-0.20 (0.1: tum's constructor)
      command_dead_time_s: [0.0, 0.25]          # firmware part: with command_delay_s the whole is 0.1-0.37 s (tum 0.10 ... UFV median 0.33-0.37)
      velocity_per_sin_tilt_m_s: [17.0, 25.0]   # tum 17.5-17.8, UFV 22-25
      velocity_time_constant_s: [1.5, 2.6]      # tum 1.72, UFV 2.0-2.6
      climb_rate_per_gaz_m_s: [0.55, 0.9]       # tum 0.6 up, UFV 0.83-0.88, kit 0.885
      hover_brake_time_constant_s: [0.45, 0.9]  # ASU 0.38-1.15, median 0.68
      flow_scale: [0.75, 1.03]                  # TUD 0.77 / 0.85, odometry 0.57-1.03
      yaw_drift_rad_s: [-0.0035, 0.0035]        # up to 0.2 deg/s either way (TUD 0.15 deg/s)
    harsh:                         # chosen: the default with delays and noise doubled, plus gusts
      start_distance_m: [0.95, 1.05]
      start_bearing_rad: [-0.0873, 0.0873]
      start_heading_rad: [-3.1416, 3.1416]
      marker_yaw_rad: [1.4835, 1.6581]
      noise_scale: [1.6, 2.4]          # 2x default
      image_noise_scale: [1.6, 2.4]    # 2x default
      command_delay_s: [0.2, 0.24]     # 2x default
      navdata_delay_s: [0.08, 0.14]    # 2x default
      video_delay_s: [0.15, 0.24]      # 2x default
      command_jitter_s: [0.0, 0.02]    # 2x default
      navdata_jitter_s: [0.0, 0.02]    # 2x default
      video_jitter_s: [0.0, 0.02]      # 2x default
      wind_speed_m_s: [0.0, 0.1]
      gust_std_m_s: [0.1, 0.2]         # chosen: gusts of ~0.15 m/s, 4 % of the AR.Drone's top speed
      focal_error: [-0.01, 0.01]
      principal_point_error_px: [-3.0, 3.0]
      mount_tilt_error_rad: [-0.0087, 0.0087]
      marker_size_error: [-0.01, 0.01]
