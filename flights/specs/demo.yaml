# The embedded demo flight: what `make demo` and `uavdepth demo` fly.
#
# A ~1 km loop over the simulated city at 30-40 m, with RTS-Mono-XS running
# on every frame of a forward camera pitched down 15 degrees (the paper's
# 480x270 flight camera).  Copy this file to start your own spec; every key
# not written here takes its default (see flights/spec.py).
name: demo-urban-loop

mission:
  # Take-off point (WGS84 degrees, AMSL metres) - PX4 SITL's default home.
  home: {lat: 47.397742, lon: 8.545594, alt: 488.0}
  cruise_speed: 8.0          # m/s between waypoints unless an item says otherwise
  max_speed: 12.0
  route:
    # The loop follows streets of the demo city (vehicle.sim.world_seed: 7):
    # downtown towers reach ~70 m, so at 30-40 m the vehicle flies between
    # buildings, never through them (tests/flights/test_demo_route.py checks).
    - {type: takeoff, alt: 30}
    # Positions as metres north/east of home (or lat/lon); alt is relative to home.
    - {type: waypoint, north: 56, east: 56, alt: 30}              # corner of the home park
    - {type: waypoint, north: 263, east: 56, alt: 35, speed: 8}
    - {type: waypoint, north: 263, east: 277, alt: 35}
    - {type: loiter, north: 263, east: 277, alt: 35, time: 3}     # hover at the crossing, look down the street
    - {type: waypoint, north: 56, east: 277, alt: 40}
    - {type: waypoint, north: 56, east: 56, alt: 35}
    - {type: rtl}                                                   # home over the park
  geofence:
    max_alt: 120             # metres above home
    max_distance: 600        # metres from home

vehicle:
  connect: udpin://0.0.0.0:14540   # a real autopilot's MAVLink URL (ignored with `sim:`)
  sim:
    speed: 2                 # x real time: on 2 cores RTS-Mono-XS keeps up with every frame at 2x (a third of
                             # them are dropped at 4x); lockstep: true makes the sim wait for the renderer and
                             # the depth worker instead, so every frame gets depth at whatever pace they allow
    wind: "2@270"            # 2 m/s from the west, with gusts
    seed: 1
    world_seed: 7            # which procedural city

camera:
  source: sim                # or a device index (0), a video file, an rtsp:// URL
  width: 480
  height: 270
  hfov_deg: 90
  rate_hz: 5                 # frames per second of sim time (the paper saved every 100th frame; 5 Hz keeps the record ~0.08 GB)
  mount: {x: 0.15, y: 0.0, z: 0.05, pitch_deg: -15}

perception:
  models: [rtsmono-xs]
  # input_size: [640, 192]   # each model runs at its card's input size (`uavdepth models list`) unless set here
  backend: auto              # onnxruntime, or openvino on Intel CPUs
  threads: 2

record:
  out: out/demo
  image_encoding: jpeg
  every_n: 1
  compression: lz4          # MCAP chunks; zstd: ~1.6x smaller records for ~1.7x the writer's CPU
  depth_codec: log16z       # depth as a log code (<= 0.095 % error), zstd; log16: a 16-bit PNG of it (1.8x); 32FC1: float
  depth_preview_hz: 2       # a colourised JPEG of each depth channel twice a second (Foxglove's image panel shows it)
