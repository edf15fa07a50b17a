# Parameters of the device_scheduler node: what `wpmec run` gives it by default (no recording).
# Generated from wpmec_bringup.graph.node_parameters(); do not edit by hand. Regenerate with
#   .venv/bin/python tests/unit/test_package_files.py --write-params
# Use (after `colcon build` and `source install/setup.bash`):
#   ros2 run wpmec_scheduler device_scheduler --ros-args --params-file \
#     $(ros2 pkg prefix wpmec_scheduler)/share/wpmec_scheduler/config/device_scheduler.yaml
# Override one value with `-p key:=value` after it, e.g. -p scheduler.device_side:=mural
device_scheduler:
  ros__parameters:
    world:
      area_side: 1000.0
      street_spacing: 100.0
      num_devices: 40
      num_uavs: 4
      num_aps: 4
      ap_height: 5.0
      laser_position:
      - 500.0
      - 500.0
      - 0.0
      slot_length: 1.0
      uav_altitude: 10.0
      seed: 0
    channel:
      reference_gain: 1.0e-05
      bandwidth: 1000000.0
      noise_power: 1.0e-14
      ap_gain: 200.0
      ap_path_loss_exponent: 2.0
      ap_power: 60.0
      laser_aperture: 0.01
      laser_optical_efficiency: 0.2
      laser_beam_size: 0.05
      laser_attenuation: 1.0e-06
      laser_divergence: 3.4e-05
      laser_power: 200.0
    device:
      cpu_frequency: 500000000.0
      cycles_per_bit: 50.0
      energy_coefficient: 1.0e-28
      tx_power: 0.1
      harvest_efficiency: 0.5
      battery_capacity: 0.5
      speed_min: 0.5
      speed_max: 5.555555555555555
      p_straight: 0.5
    uav:
      cpu_frequency: 2500000000.0
      energy_coefficient: 1.0e-28
      laser_efficiency: 0.8
      battery_capacity: 400.0
      initial_energy_min: 0.5
      initial_energy_max: 1.0
      max_speed: 50.0
      zeta1: 4.63e-05
      zeta2: 112.5
    scheduling:
      tau_rule: exact
      psi_beta: 0.0
      psi_waypoint: 1.0
      psi_tau: 0.001
      max_rounds: 3
    reward:
      efficiency_scale: 10000000.0
      violation_penalty: 1.0
    scheduler:
      device_side: mural
