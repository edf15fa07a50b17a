# Parameters of the recorder node: what `wpmec run` gives it by default (`wpmec run --record`).
# Generated from wpmec_bringup.graph.node_parameters(); do not edit by hand. Regenerate with
#   .venv/bin/python tests/unit/test_package_files.py --write-params
# Use (after `colcon build` and `source install/setup.bash`):
#   ros2 run wpmec_sim recorder --ros-args --params-file \
#     $(ros2 pkg prefix wpmec_sim)/share/wpmec_sim/config/recorder.yaml
# Override one value with `-p key:=value` after it, e.g. -p bag_dir:=runs/mine/bag
recorder:
  ros__parameters:
    num_uavs: 4
    bag_dir: ''
    algorithm: mural
    device_side: mural
    scenario: "world:\n  area_side: 1000.0\n  street_spacing: 100.0\n  num_devices:\
      \ 40\n  num_uavs: 4\n  num_aps: 4\n  ap_height: 5.0\n  laser_position:\n  -\
      \ 500.0\n  - 500.0\n  - 0.0\n  slot_length: 1.0\n  uav_altitude: 10.0\n  seed:\
      \ 0\nchannel:\n  reference_gain: 1.0e-05\n  bandwidth: 1000000.0\n  noise_power:\
      \ 1.0e-14\n  ap_gain: 200.0\n  ap_path_loss_exponent: 2.0\n  ap_power: 60.0\n\
      \  laser_aperture: 0.01\n  laser_optical_efficiency: 0.2\n  laser_beam_size:\
      \ 0.05\n  laser_attenuation: 1.0e-06\n  laser_divergence: 3.4e-05\n  laser_power:\
      \ 200.0\ndevice:\n  cpu_frequency: 500000000.0\n  cycles_per_bit: 50.0\n  energy_coefficient:\
      \ 1.0e-28\n  tx_power: 0.1\n  harvest_efficiency: 0.5\n  battery_capacity: 0.5\n\
      \  speed_min: 0.5\n  speed_max: 5.555555555555555\n  p_straight: 0.5\nuav:\n\
      \  cpu_frequency: 2500000000.0\n  energy_coefficient: 1.0e-28\n  laser_efficiency:\
      \ 0.8\n  battery_capacity: 400.0\n  initial_energy_min: 0.5\n  initial_energy_max:\
      \ 1.0\n  max_speed: 50.0\n  zeta1: 4.63e-05\n  zeta2: 112.5\nscheduling:\n \
      \ tau_rule: exact\n  psi_beta: 0.0\n  psi_waypoint: 1.0\n  psi_tau: 0.001\n\
      \  max_rounds: 3\nreward:\n  efficiency_scale: 10000000.0\n  violation_penalty:\
      \ 1.0\n"
