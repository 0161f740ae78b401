# Stage parameters of the paper's Table 1 (SI units); use with
#   ros2 run piezo_ros piezo_stage --ros-args --params-file config/paper_table1.yaml
/**:
  ros__parameters:
    rate_hz: 1000.0
    m: 2.17           # kg
    b: 4378.67        # N s / m
    k: 300000.0       # N / m
    d: 9.013e-07      # m / V
    alpha: 0.38
    beta: 0.0335      # 1 / V
    gamma: 0.0295     # 1 / V
    f_ext: 0.0        # N
    voltage_min: -30.0  # V
    voltage_max: 150.0  # V
