# The drive of test/data/real_stage_train.csv for the stage piezo_identify fitted to it: a
# bipolar 1 Hz sine between -150 V and 150 V (make demo runs it):
#   piezo_identify test/data/real_stage_train.csv --out mine.yaml
#   piezo_experiment --params-file mine.yaml --waveform-params config/real_stage_sine.yaml \
#       --out runs/real_stage
/**:
  ros__parameters:
    shape: sine
    offset: -150.0
    amplitude: 300.0
    frequency_hz: 1.0
    cycles: 3
    rate_hz: 1000.0
