# wmr_control robot parameters (SI units). Every node reads this '/**' section.
/**:
  ros__parameters:
    chassis:
      # chassis mass M (whole vehicle) [kg]; docs/errata.md: the DTU vehicle weighs about 80 kg
      mass: 80.0
      # yaw moment of inertia I about the centre of mass [kg*m^2]; uniform box l x b: M (l^2 + b^2) / 12
      inertia: 4.9333
      # h: centre of mass ahead of the axle midpoint R (along X_R) [m]; centre of mass at the chassis centre: h = d_f - l/2
      com_offset: 0.15
      # b: distance between the wheels (eq. 2) [m]; design value for an 80 kg AGV
      track_width: 0.5
      # r: wheel radius (eq. 1-3) [m]; design value for an 80 kg AGV
      wheel_radius: 0.1
      # l: chassis length (Fig. 1) [m]; design value
      length: 0.7
      # d_f: distance from the wheel axis to the front [m]; design value
      front_distance: 0.5
    motor:
      # N: motor turns per wheel turn (omega_m = N omega) [1]; sized to the top speed: no-load 48 V / K_e / N = 8.8 rad/s = 0.88 m/s at the wheel
      gear_ratio: 90.0
      # K_t = T_m / i_a [N*m/A]; Maxon RE40 48 V (148867) datasheet
      torque_constant: 0.0603
      # K_e = e / omega_m [V*s/rad]; Maxon RE40 48 V (148867) datasheet: speed constant 158 rpm/V
      back_emf_constant: 0.0604386
      # R_a [ohm]; Maxon RE40 48 V (148867) datasheet
      armature_resistance: 1.16
      # L_a [H]; Maxon RE40 48 V (148867) datasheet
      armature_inductance: 0.00033
      # J_r: rotor, gear and wheel inertia referred to the motor shaft [kg*m^2]; Maxon RE40 48 V (148867) datasheet: rotor 1.34e-5, plus a 2 kg wheel disc (0.01 kg m^2) / N^2
      rotor_inertia: 1.4635e-05
      # b_m: viscous friction at the motor shaft [N*m*s/rad]; assumed: 0.8 mN m of the no-load friction at 7580 rpm
      viscous_friction: 1e-06
      # tau_c: Coulomb friction at the motor shaft [N*m]; Maxon RE40 48 V (148867) datasheet: K_t * no-load current 69 mA - b_m * no-load speed
      coulomb_friction: 0.00337
      # T_s: breakaway torque; a shaft at rest stays at rest below it (Karnopp stick-slip) [N*m]; assumed 1.5 x tau_c (Armstrong-Helouvry et al. 1994, ref. [20])
      stiction_torque: 0.005
      # armature current saturation |i| <= i_max (0: no limit) [A]; assumed drive peak limit, about 2 x the 3.12 A nominal current
      current_limit: 6.0
      # motor supply: commands are clamped to +-this [V]; Maxon RE40 48 V (148867) datasheet: nominal voltage
      supply_voltage: 48.0
      # start dead zone of the drive: |u| below it gives 0 V at the armature [V]; assumed H-bridge dead band, about 1 % of the supply
      dead_zone: 0.5
