# An identification run: voltage steps of changing size and direction, each held 0.1 s
# (several slow time constants b/k = 14.6 ms). Steps excite the fast pole (b/m, about
# 0.5 ms) that slow triangles hide, so b and k are determined separately, and the
# reversals of changing depth trace the hysteresis. Record it, then fit it:
#   piezo_experiment --waveform-params config/identify_steps.yaml --out runs/steps
#   piezo_identify runs/steps --out runs/steps_params.yaml
/**:
  ros__parameters:
    shape: steps
    levels: [0.0, 40.0, 80.0, 20.0, 100.0, 60.0, 90.0, 10.0, 70.0, 30.0, 50.0, 0.0]
    dwell_s: 0.1
    cycles: 2
    rate_hz: 1000.0
