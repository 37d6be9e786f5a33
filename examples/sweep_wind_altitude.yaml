# A sweep for `uavdepth batch`: the demo flight in calm air and in a 6 m/s westerly, at two altitudes, over the
# demo city, with and without a GPS outage 40 s after arming - 8 flights, each with RTS-Mono-XS on every frame.
#
#   uavdepth batch examples/sweep_wind_altitude.yaml --plan-only     # list the flights, fly nothing
#   uavdepth batch examples/sweep_wind_altitude.yaml --out out/wind  # fly them (Ray on this machine)
#   uavdepth replay out/wind --models litemono && uavdepth compare out/wind
#
# Keys are dotted paths into the flight spec; `*` is every item of a list that has the key. See docs/fleet.md.
name: wind-by-altitude
base: demo                    # the embedded demo spec (flights/specs/demo.yaml); or a spec file next to this one
fly:
  models: [rtsmono-xs]
  lockstep: true              # the sim waits for the camera: no frame is dropped however loaded the machine is
  speed: 4
  cpus: 2                     # what each flight holds: the sim, its renderer and the depth model
  timeout: 1800
grid:
  vehicle.sim.wind: ["0@0", "6@270"]
  mission.route.*.alt: [35, 60]   # the demo city's towers reach ~70 m: the demo route stays between them at 35
flights:                      # each crossed with the grid
  - {}
  - {vehicle.sim.faults: ["gps-loss@arm+40"]}
