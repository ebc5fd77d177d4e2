# Piezo XY nanopositioner of paper 002 (eq 15, section 4) with 2DOF-PI2D at 30 kHz, designed
# with the delay (eqs 11-14) on the Butterworth circle R = 0.85 w1 as in the paper's experiment.
#
# Units: the actuator channel is the DAQ output u [V] (the amplifier makes 20 u + 100 V of it),
# the sensor channel the position [m]. Eq (15) maps u to the sensor voltage (10 V per 50 um), so
# in SI every sigma^2 is the paper's times 5e-6 m/V: 1.024e7 -> 51.2. Both `modes` lists, the
# simulated plant's and the controller's, are in these m/V.
# Delay (eq 3): tau = Ts/2 + tau_fix = 16.7 us + 90 us at 30 kHz. The simulator adds tau_fix;
# the Ts/2 is its zero-order hold.
name: piezo-pi2d
loop:
  rate-hz: 30000
  realtime:
    # As in fsm-pid-alpha.yaml, for a 2-core VM without PREEMPT_RT: pinned to CPU 1, and a
    # hybrid wait, because the kernel wakes a sleeping thread ~20 us late there. 20 us of spin of
    # the 33.3 us period is 60 % of a core, under the kernel's RT throttling (95 %).
    # On a PREEMPT_RT PC with an isolated CPU: wait: sleep (or a few us of spin-us).
    priority: 80
    cpu: 1
    wait: hybrid
    spin-us: 20
    without-privilege: refuse
    overrun-policy: skip  # a missed period is gone; running it late helps no real plant
    # Missed periods in a row that trip the safe state. The simulated plant advances one sample
    # per executed cycle, so a stall costs it nothing, and a loaded 2-core VM without PREEMPT_RT
    # stalls the loop now and then (hypervisor, RT throttling: 54 ms and 100 ms seen):
    # 15000 = 0.5 s at 30 kHz rides that out. Real hardware keeps moving while the loop stalls:
    # there keep the strict trip, 10 on a PREEMPT_RT lab PC.
    max-consecutive-overruns: 15000
backend:
  type: sim
  options:
    seed: 1
    plants:
      - kind: piezo-xy
        name: stage
        # The plant: eq (15)'s four modes by default; the same list as the controller's below.
        modes:
          - [51.2, 99, 2.025e7]
          - [0.05, 7.76, 6.026e7]
          - [0.3125, 13.01, 6.61e7]
          - [0.6125, 15.86, 9.83e7]
axes:
  - name: x
    sensor: stage.x.position
    actuator: stage.x.u
    controller: &pi2d
      method: pi2d
      modes:                       # [sigma^2, 2 zeta w, w^2], the first designs
        - [51.2, 99, 2.025e7]
        - [0.05, 7.76, 6.026e7]
        - [0.3125, 13.01, 6.61e7]
        - [0.6125, 15.86, 9.83e7]
      delay: 106.667e-6
      radius-ratio: 0.85
    limits:
      reference: [-10.0e-6, 10.0e-6]   # the 20 um stroke about the bias point
      output: [-5.0, 5.0]              # V, the DAQ range (0..200 V on the stack)
      following-error: 5.0e-6
      saturation-time: 0.01
      stale-cycles: 5
    safe-output: 0.0                   # 100 V bias: the middle of the stroke
  - name: y
    sensor: stage.y.position
    actuator: stage.y.u
    controller: *pi2d
    limits:
      reference: [-10.0e-6, 10.0e-6]
      output: [-5.0, 5.0]
      following-error: 5.0e-6
      saturation-time: 0.01
      stale-cycles: 5
    safe-output: 0.0
# The stability gate (README "The stability gate") finds only 2.2 dB of upper gain margin in the
# sampled loop, at the fourth mode (1.58 kHz, zeta 8e-4), which the design (on the first mode)
# does not shape: below the default 3 dB floor. This config accepts it at a 2 dB floor, and says
# so here rather than with allow-low-margin (which would accept any stable loop). With
# `filters: [{notch: auto}]` under each axis (README "Notch and low-pass filters") modes 2-4 are
# notched and the margin is the PI2D loop's own, 3.0 dB at its 482 Hz phase crossover, for 2.1 deg
# of phase margin (26.4 -> 24.3 deg): the paper's design at R = 0.85 w1 has no more to give there.
safety-gate:
  upper-gain-margin-db: 2
