<?xml version="1.0"?>
<!--
  uavdepth octocopter: a flat 8-rotor "octo X" of ~1 m motor-to-motor diagonal and 8 kg,
  the class of vehicle the RTS-Mono paper flew (an octocopter carrying a Jetson Orin and a USB camera).

  Written for uavdepth (not derived from another model).  Where the numbers come from:
  * mass 8.0 kg: frame ~2.6 kg + 8 motors/ESCs/props ~2.4 kg + 6S 16 Ah Li-ion/LiPo ~2.2 kg + payload
    (companion computer, camera, GNSS, telemetry) ~0.8 kg; typical of 1 m hobby/industrial octos
    (e.g. Tarot X8-class frames flown with 15-inch props).
  * inertia: eight 0.30 kg motor+prop+arm-tip masses on a 0.5 m radius give Izz = 8 * 0.3 * 0.5^2 = 0.60,
    Ixx = Iyy = 0.30; the central body (5.6 kg, ~0.3 m box) adds ~0.05 / 0.05 / 0.02.
    => Ixx = Iyy = 0.35 kg m^2, Izz = 0.62 kg m^2 (0.2581 / 0.4573 slug ft^2).
  * rotors: arms at azimuth 22.5 deg + k * 45 deg, radius 0.50 m (structural frame: x aft, y right, z up).
    Each rotor is an external_reactions force along body -Z whose magnitude sim/vehicle.py sets every step
    from its rotor model (T = kT * omega^2 with a first-order motor lag); the rotors' drag torques
    (Q = kQ * omega^2, alternating spin directions) are summed into the "yaw" moment.
    Why external_reactions and not JSBSim propulsion: JSBSim's electric engine + propeller needs
    J-dependent CT/CP tables for a 15-inch prop that we do not have measured data for, its electric motor
    has no spin-up lag, and it couples thrust to airspeed in a way tuned for fixed-wing propellers.
    The issue asks for thrust and torque proportional to omega^2 with a motor time constant, which is
    exactly (and only) what the Python rotor model computes; JSBSim then does what it is good at:
    6-DoF rigid-body integration on the WGS84 earth, the atmosphere and wind, aerodynamic drag and ground contact.
  * body drag: quadratic, per body axis: CdA_x = CdA_y = 0.08 m^2 (0.861 ft^2, a ~0.3 m body + arms,
    Cd ~ 1), CdA_z = 0.25 m^2 (2.69 ft^2, body + rotor discs seen edge-on in vertical flow).  At 8 m/s
    horizontal this is 3.9 N, a ~3 deg extra tilt, as observed on octos of this size.
  * landing gear: four skid feet 0.25 m below the CG; springs 2000 N/m (137 lbf/ft) and dampers
    88 N s/m (6 lbf s/ft) each: ~1 cm static deflection, ~0.7 of critical damping.
-->
<fdm_config name="octocopter" version="2.0" release="ALPHA">
  <fileheader>
    <author> uavdepth </author>
    <filecreationdate> 2026-12-13 </filecreationdate>
    <description> Flat octocopter (octo X), 8 kg, 1 m, rotors as external forces driven by sim/vehicle.py </description>
  </fileheader>

  <metrics>
    <wingarea unit="FT2"> 1.0 </wingarea>
    <wingspan unit="FT"> 3.28 </wingspan>
    <chord unit="FT"> 1.0 </chord>
    <htailarea unit="FT2"> 0 </htailarea>
    <htailarm unit="FT"> 0 </htailarm>
    <vtailarea unit="FT2"> 0 </vtailarea>
    <vtailarm unit="FT"> 0 </vtailarm>
    <location name="AERORP" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
    <location name="EYEPOINT" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
    <location name="VRP" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
  </metrics>

  <mass_balance>
    <ixx unit="SLUG*FT2"> 0.2581 </ixx>
    <iyy unit="SLUG*FT2"> 0.2581 </iyy>
    <izz unit="SLUG*FT2"> 0.4573 </izz>
    <ixy unit="SLUG*FT2"> 0 </ixy>
    <ixz unit="SLUG*FT2"> 0 </ixz>
    <iyz unit="SLUG*FT2"> 0 </iyz>
    <emptywt unit="KG"> 8.0 </emptywt>
    <location name="CG" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
  </mass_balance>

  <ground_reactions>
    <contact type="BOGEY" name="FOOT_0.25_0.25">
      <location unit="M"> <x> 0.25 </x> <y> 0.25 </y> <z> -0.25 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.5 </rolling_friction>
      <spring_coeff unit="LBS/FT"> 137 </spring_coeff>
      <damping_coeff unit="LBS/FT/SEC"> 6 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="FOOT_0.25_-0.25">
      <location unit="M"> <x> 0.25 </x> <y> -0.25 </y> <z> -0.25 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.5 </rolling_friction>
      <spring_coeff unit="LBS/FT"> 137 </spring_coeff>
      <damping_coeff unit="LBS/FT/SEC"> 6 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="FOOT_-0.25_0.25">
      <location unit="M"> <x> -0.25 </x> <y> 0.25 </y> <z> -0.25 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.5 </rolling_friction>
      <spring_coeff unit="LBS/FT"> 137 </spring_coeff>
      <damping_coeff unit="LBS/FT/SEC"> 6 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="FOOT_-0.25_-0.25">
      <location unit="M"> <x> -0.25 </x> <y> -0.25 </y> <z> -0.25 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.5 </rolling_friction>
      <spring_coeff unit="LBS/FT"> 137 </spring_coeff>
      <damping_coeff unit="LBS/FT/SEC"> 6 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
  </ground_reactions>

  <propulsion/>

  <external_reactions>
    <force name="rotor1" frame="BODY">
      <location unit="M"> <x> -0.4619 </x> <y> 0.1913 </y> <z> 0.05 </z> </location>
      <direction> <x> 0 </x> <y> 0 </y> <z> -1 </z> </direction>
    </force>
    <force name="rotor2" frame="BODY">
      <location unit="M"> <x> -0.1913 </x> <y> 0.4619 </y> <z> 0.05 </z> </location>
      <direction> <x> 0 </x> <y> 0 </y> <z> -1 </z> </direction>
    </force>
    <force name="rotor3" frame="BODY">
      <location unit="M"> <x> 0.1913 </x> <y> 0.4619 </y> <z> 0.05 </z> </location>
      <direction> <x> 0 </x> <y> 0 </y> <z> -1 </z> </direction>
    </force>
    <force name="rotor4" frame="BODY">
      <location unit="M"> <x> 0.4619 </x> <y> 0.1913 </y> <z> 0.05 </z> </location>
      <direction> <x> 0 </x> <y> 0 </y> <z> -1 </z> </direction>
    </force>
    <force name="rotor5" frame="BODY">
      <location unit="M"> <x> 0.4619 </x> <y> -0.1913 </y> <z> 0.05 </z> </location>
      <direction> <x> 0 </x> <y> 0 </y> <z> -1 </z> </direction>
    </force>
    <force name="rotor6" frame="BODY">
      <location unit="M"> <x> 0.1913 </x> <y> -0.4619 </y> <z> 0.05 </z> </location>
      <direction> <x> 0 </x> <y> 0 </y> <z> -1 </z> </direction>
    </force>
    <force name="rotor7" frame="BODY">
      <location unit="M"> <x> -0.1913 </x> <y> -0.4619 </y> <z> 0.05 </z> </location>
      <direction> <x> 0 </x> <y> 0 </y> <z> -1 </z> </direction>
    </force>
    <force name="rotor8" frame="BODY">
      <location unit="M"> <x> -0.4619 </x> <y> -0.1913 </y> <z> 0.05 </z> </location>
      <direction> <x> 0 </x> <y> 0 </y> <z> -1 </z> </direction>
    </force>    <moment name="yaw" frame="BODY">
      <direction> <x> 0 </x> <y> 0 </y> <z> 1 </z> </direction>
    </moment>
  </external_reactions>

  <aerodynamics>
    <!-- Quadratic body drag per body axis: F = -0.5 rho CdA v |v| with v the air-relative body velocity. -->
    <axis name="X">
      <function name="aero/force/drag_x">
        <product>
          <value> -0.5 </value> <property> atmosphere/rho-slugs_ft3 </property> <value> 0.861 </value>
          <property> velocities/u-aero-fps </property>
          <abs> <property> velocities/u-aero-fps </property> </abs>
        </product>
      </function>
    </axis>
    <axis name="Y">
      <function name="aero/force/drag_y">
        <product>
          <value> -0.5 </value> <property> atmosphere/rho-slugs_ft3 </property> <value> 0.861 </value>
          <property> velocities/v-aero-fps </property>
          <abs> <property> velocities/v-aero-fps </property> </abs>
        </product>
      </function>
    </axis>
    <axis name="Z">
      <function name="aero/force/drag_z">
        <product>
          <value> -0.5 </value> <property> atmosphere/rho-slugs_ft3 </property> <value> 2.69 </value>
          <property> velocities/w-aero-fps </property>
          <abs> <property> velocities/w-aero-fps </property> </abs>
        </product>
      </function>
    </axis>
  </aerodynamics>
</fdm_config>
