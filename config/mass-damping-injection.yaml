# The 1.5 kg mass of paper 001 section V under damping-injection impedance control:
# zeta = 1, A = 15, vmax = 2 m/s, emax = 0.1 m -> kc = 2400 N/m, b = 120 N s/m, k = 36000 N/m,
# mc = 0.1 kg. Move it 1 m with a smooth step; the error should stay below emax.
name: mass-damping-injection
loop:
  rate-hz: 10000
backend:
  type: sim
  options:
    seed: 1
    plants:
      - kind: mass
        name: mass
        mass_kg: 1.5
axes:
  - name: x
    sensor: mass.position
    actuator: mass.force
    controller:
      method: damping-injection
      mass: 1.5
      zeta: 1.0
      A: 15
      vmax: 2.0
      emax: 0.1
    limits:
      reference: [-2.0, 2.0]
      output: [-1000.0, 1000.0]
      following-error: 0.5
    safe-output: 0.0
