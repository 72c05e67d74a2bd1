# Default parameters of the emulated rig graph (flexhinge-bringup --params-file ...).
# Copy and edit; `flexhinge-param dump /<node>` prints the live values in the same form.
/**:
  ros__parameters:
    sample_rate_hz: 2000.0      # must be the same for every node
    time_mode: lockstep         # lockstep | realtime
    use_sim_time: true          # node clocks follow /clock from the plant

plant:
  ros__parameters:
    model: model                # model (thesis simulation) | rig (thesis hardware) | file path
    computation_delay_samples: 1
    seed: 0
    required_commands: "torque,force,v1a,v2a"
    command_timeout_s: 1.0
    clock_publish_every: 10     # /clock at 200 Hz; every message carries its exact sample stamp
    publish_truth: true         # /rig/truth: exact outputs (no noise, no quantisation)
    publish_applied: true       # /rig/applied: actuator values after delay and saturation
    realtime_pacing: sleep      # realtime: sleep | spin (a core at 100 %, fewer late periods)

nominal_holder:
  ros__parameters:
    calibration: model          # the PID is designed on this model
    crossover_hz: 5.0
    deflection_deg: 0.0         # live: flexhinge-param set /nominal_holder deflection_deg:=8.5

shaker_holder:
  ros__parameters:
    calibration: model
    crossover_hz: 15.0
    position_m: 0.0

damper_a:
  ros__parameters:
    law: "off"                  # off | ppf | rfc
    parameterisation: normalised
    gain_ratio: 0.51            # thesis Table 1 (PPF)
    zeta_c: 0.12
    freq_ratio: 1.30

damper_b:
  ros__parameters:
    law: "off"
    parameterisation: normalised
    gain_ratio: 0.51
    zeta_c: 0.12
    freq_ratio: 1.30
