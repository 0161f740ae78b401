# The paper's triangular drive: 0 -> 100 V -> 0 at 1 Hz (Figs 3, 5, 7, 8); use with
#   ros2 run piezo_ros piezo_waveform --ros-args --params-file config/triangle_100V_1Hz.yaml
/**:
  ros__parameters:
    shape: triangle
    amplitude: 100.0     # V
    offset: 0.0         # V
    frequency_hz: 1.0
    cycles: 5
    symmetry: 0.5
    phase: 0.0          # rad
    rate_hz: 1000.0
