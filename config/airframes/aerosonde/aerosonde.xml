<?xml version="1.0"?>
<?xml-stylesheet type="text/xsl" href="http://jsbsim.sourceforge.net/JSBSim.xsl"?>
<fdm_config name="aerosonde" version="2.0" release="ALPHA"
    xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
    xsi:noNamespaceSchemaLocation="http://jsbsim.sourceforge.net/JSBSim.xsd">

  <fileheader>
    <author> aerosonde-ftc project </author>
    <filecreationdate> 2026-12-14 </filecreationdate>
    <version> 1 </version>
    <description> Aerosonde small UAV (11 kg, 2.9 m span), linear-coefficient model of
      Beard and McLain </description>
    <reference refID="BM2012" author="R. W. Beard and T. W. McLain"
               title="Small Unmanned Aircraft: Theory and Practice, Princeton University Press"
               date="2012"/>
    <reference refID="mavsim" author="R. W. Beard"
               title="randybeard/mavsim_public, mavsim_python/parameters/aerosonde_parameters.py"
               date="2023"/>
    <note>
      Parameter set pinned: the Python set of the mavsim_public repository (ref. mavsim), re-typed
      here, every number in SI with a JSBSim unit attribute (JSBSim converts to ft, slug, lbf).
      Published Aerosonde sets disagree: the repository's MATLAB file has C_Y_beta -0.83,
      C_ell_r 0.045 and C_n_p -0.069 where the Python set has -0.98, 0.25 and 0.069; the book's
      appendix E differs again in places. This file uses the Python set throughout.
    </note>
    <note>
      Model structure (BM2012 ch. 4): forces and moments linear in beta, p b/(2V), r b/(2V),
      q c/(2V) and the surface deflections; lift blended to a flat plate past stall with the
      sigmoid sigma(alpha) of BM2012 sec. 4.2 (M = 50, alpha0 = 0.47 rad); pitching moment
      linear in alpha. Coefficients whose published value is 0 (C_Y_0, C_Y_p, C_Y_r, C_ell_0,
      C_n_0, C_D_q) are left out. Moments are taken about the CG (AERORP = CG).
      Drag: the linear polar C_D = C_D_0 + C_D_alpha alpha + C_D_delta_e |delta_e|
      (the linear form of BM2012 sec. 4.2; the elevator term uses |delta_e| as JSBSim's own c172p does, so a
      deflection never reduces drag). The Python set also lists e = 0.9 for the quadratic polar
      C_D_p + C_L^2/(pi e AR), but with its C_D_p = 0 that polar gives about 0.006 at cruise
      (no parasite drag); the linear polar is used and e is not.
      JSBSim evaluates DRAG/SIDE/LIFT in wind axes, BM2012 lift and drag in stability axes:
      the drag then has a body-y component -D sin(beta), which adds -rho S V C_D / (2 m)
      (about 4 % of Y_v at cruise) to the side-force derivative of BM2012 table 5.1.
    </note>
    <note>
      Thrust (no JSBSim engine): an external body-x force at the CG, BM2012 sec. 4.3,
      F = 1/2 rho S_prop C_prop ((k_motor delta_t)^2 - V^2), with S_prop = 0.2027 m^2 (ref.
      mavsim), C_prop = 1 and k_motor = 80 m/s (BM2012 appendix E), no propeller torque. The
      repository's newer battery/motor/propeller model (McLain's addendum) is not used: the
      thrust only sets the throttle the simulator's autopilot holds.
      Throttle command: fcs/throttle-cmd-norm in [0, 1].
    </note>
    <note>
      Controls and signs (JSBSim convention, BM2012 agrees): fcs/aileron-cmd-norm,
      fcs/elevator-cmd-norm and fcs/rudder-cmd-norm in [-1, 1] map linearly to
      +/- 30 deg (0.5236 rad) of fcs/left-aileron-pos-rad (= delta_a), fcs/elevator-pos-rad
      (= delta_e) and fcs/rudder-pos-rad (= delta_r). Positive aileron rolls right
      (C_ell_delta_a positive), positive elevator pitches nose down (C_m_delta_e negative), positive
      rudder yaws nose left (C_n_delta_r negative, trailing edge left).
      Products of inertia: BM2012 use J_xz = integral of x z dm (0.1204 kg m^2) and the
      inertia tensor [[J_x, 0, -J_xz], [0, J_y, 0], [-J_xz, 0, J_z]]. JSBSim puts its ixz
      element into the tensor with a plus sign (FGMassBalance: J_13 = +ixz; checked on the
      matrix JSBSim 1.3.3 builds from this file, FGMassBalance.get_J()), so ixz = -J_xz here.
      tests/test_jsbsim_plant.py checks it through the rudder roll coupling of BM2012 table 5.1.
    </note>
  </fileheader>

  <metrics>
    <wingarea unit="M2"> 0.55 </wingarea>
    <wingspan unit="M"> 2.8956 </wingspan>
    <chord unit="M"> 0.18994 </chord>
    <htailarea unit="M2"> 0 </htailarea>
    <htailarm unit="M"> 0 </htailarm>
    <vtailarea unit="M2"> 0 </vtailarea>
    <vtailarm unit="M"> 0 </vtailarm>
    <location name="AERORP" unit="M">
      <x> 0 </x>
      <y> 0 </y>
      <z> 0 </z>
    </location>
    <location name="EYEPOINT" unit="M">
      <x> 0 </x>
      <y> 0 </y>
      <z> 0 </z>
    </location>
    <location name="VRP" unit="M">
      <x> 0 </x>
      <y> 0 </y>
      <z> 0 </z>
    </location>
  </metrics>

  <mass_balance>
    <ixx unit="KG*M2"> 0.8244 </ixx>
    <iyy unit="KG*M2"> 1.135 </iyy>
    <izz unit="KG*M2"> 1.759 </izz>
    <ixy unit="KG*M2"> 0 </ixy>
    <ixz unit="KG*M2"> -0.1204 </ixz>   <!-- = -J_xz of BM2012: see the note above -->
    <iyz unit="KG*M2"> 0 </iyz>
    <emptywt unit="KG"> 11.0 </emptywt>
    <location name="CG" unit="M">
      <x> 0 </x>
      <y> 0 </y>
      <z> 0 </z>
    </location>
  </mass_balance>

  <ground_reactions>
    <!-- Skids so a crashed or landed aircraft rests on the ground; never touched in flight. -->
    <contact type="STRUCTURE" name="NOSE">
      <location unit="M">
        <x> -0.5 </x>
        <y> 0 </y>
        <z> -0.2 </z>
      </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <spring_coeff unit="N/M"> 2000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 200 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="LEFT_MAIN">
      <location unit="M">
        <x> 0.2 </x>
        <y> -0.3 </y>
        <z> -0.2 </z>
      </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <spring_coeff unit="N/M"> 2000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 200 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="RIGHT_MAIN">
      <location unit="M">
        <x> 0.2 </x>
        <y> 0.3 </y>
        <z> -0.2 </z>
      </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <spring_coeff unit="N/M"> 2000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 200 </damping_coeff>
    </contact>
  </ground_reactions>

  <propulsion/>

  <external_reactions>
    <force name="thrust" frame="BODY">
      <function>
        <description> Propeller thrust, BM2012 sec. 4.3 (lbf) </description>
        <product>
          <value> 0.5 </value>
          <property> atmosphere/rho-slugs_ft3 </property>
          <value> 2.18184464 </value>          <!-- S_prop = 0.2027 m^2 in ft^2 -->
          <value> 1.0 </value>                 <!-- C_prop -->
          <difference>
            <product>
              <value> 68889.0 </value>         <!-- k_motor^2 = (80 m/s)^2 in ft^2/s^2: 262.4672^2 -->
              <property> fcs/throttle-pos-norm </property>
              <property> fcs/throttle-pos-norm </property>
            </product>
            <product>
              <property> velocities/vt-fps </property>
              <property> velocities/vt-fps </property>
            </product>
          </difference>
        </product>
      </function>
      <location unit="M">
        <x> 0 </x>
        <y> 0 </y>
        <z> 0 </z>
      </location>
      <direction>
        <x> 1 </x>
        <y> 0 </y>
        <z> 0 </z>
      </direction>
    </force>
  </external_reactions>

  <flight_control name="FCS: aerosonde">
    <property value="0.0"> fcs/throttle-cmd-norm </property>

    <channel name="Pitch">
      <aerosurface_scale name="Elevator Control">
        <input> fcs/elevator-cmd-norm </input>
        <range>
          <min> -0.5236 </min>
          <max> 0.5236 </max>
        </range>
        <output> fcs/elevator-pos-rad </output>
      </aerosurface_scale>
    </channel>

    <channel name="Roll">
      <aerosurface_scale name="Left Aileron Control">
        <input> fcs/aileron-cmd-norm </input>
        <range>
          <min> -0.5236 </min>
          <max> 0.5236 </max>
        </range>
        <output> fcs/left-aileron-pos-rad </output>
      </aerosurface_scale>
      <aerosurface_scale name="Right Aileron Control">
        <input> fcs/aileron-cmd-norm </input>
        <range>
          <min> 0.5236 </min>
          <max> -0.5236 </max>
        </range>
        <output> fcs/right-aileron-pos-rad </output>
      </aerosurface_scale>
    </channel>

    <channel name="Yaw">
      <aerosurface_scale name="Rudder Control">
        <input> fcs/rudder-cmd-norm </input>
        <range>
          <min> -0.5236 </min>
          <max> 0.5236 </max>
        </range>
        <output> fcs/rudder-pos-rad </output>
      </aerosurface_scale>
    </channel>

    <channel name="Throttle">
      <pure_gain name="fcs/throttle-pos-norm">
        <input> fcs/throttle-cmd-norm </input>
        <gain> 1.0 </gain>
        <clipto>
          <min> 0 </min>
          <max> 1 </max>
        </clipto>
      </pure_gain>
    </channel>
  </flight_control>

  <aerodynamics>

    <function name="aero/function/stall-blend">
      <description> Lift blending sigma(alpha), BM2012 sec. 4.2, M = 50, alpha0 = 0.47 rad:
        (1 + exp(-M (alpha - alpha0)) + exp(M (alpha + alpha0)))
        / ((1 + exp(-M (alpha - alpha0))) (1 + exp(M (alpha + alpha0)))) </description>
      <quotient>
        <sum>
          <value> 1.0 </value>
          <exp> <product> <value> -50.0 </value>
                          <difference> <property> aero/alpha-rad </property> <value> 0.47 </value> </difference>
                </product> </exp>
          <exp> <product> <value> 50.0 </value>
                          <sum> <property> aero/alpha-rad </property> <value> 0.47 </value> </sum>
                </product> </exp>
        </sum>
        <product>
          <sum>
            <value> 1.0 </value>
            <exp> <product> <value> -50.0 </value>
                            <difference> <property> aero/alpha-rad </property> <value> 0.47 </value> </difference>
                  </product> </exp>
          </sum>
          <sum>
            <value> 1.0 </value>
            <exp> <product> <value> 50.0 </value>
                            <sum> <property> aero/alpha-rad </property> <value> 0.47 </value> </sum>
                  </product> </exp>
          </sum>
        </product>
      </quotient>
    </function>

    <function name="aero/function/attached-flow">
      <description> 1 - sigma(alpha): weight of the attached-flow lift </description>
      <difference>
        <value> 1.0 </value>
        <property> aero/function/stall-blend </property>
      </difference>
    </function>

    <axis name="LIFT">
      <function name="aero/coefficient/CL0">
        <description> Lift_at_zero_alpha, C_L_0 = 0.23 (attached flow) </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> aero/function/attached-flow </property>
          <value> 0.23 </value>
        </product>
      </function>
      <function name="aero/coefficient/CLalpha">
        <description> Lift_due_to_alpha, C_L_alpha = 5.61 /rad (attached flow) </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> aero/function/attached-flow </property>
          <property> aero/alpha-rad </property>
          <value> 5.61 </value>
        </product>
      </function>
      <function name="aero/coefficient/CLflatplate">
        <description> Lift_of_the_stalled_wing, flat plate 2 sign(alpha) sin^2(alpha) cos(alpha),
          weighted by sigma(alpha) </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> aero/function/stall-blend </property>
          <value> 2.0 </value>
          <sin> <property> aero/alpha-rad </property> </sin>
          <abs> <sin> <property> aero/alpha-rad </property> </sin> </abs>
          <cos> <property> aero/alpha-rad </property> </cos>
        </product>
      </function>
      <function name="aero/coefficient/CLq">
        <description> Lift_due_to_pitch_rate, C_L_q = 7.95 </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> aero/ci2vel </property>
          <property> velocities/q-aero-rad_sec </property>
          <value> 7.95 </value>
        </product>
      </function>
      <function name="aero/coefficient/CLde">
        <description> Lift_due_to_elevator, C_L_delta_e = 0.13 /rad </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> fcs/elevator-pos-rad </property>
          <value> 0.13 </value>
        </product>
      </function>
    </axis>

    <axis name="DRAG">
      <function name="aero/coefficient/CD0">
        <description> Drag_at_zero_alpha, C_D_0 = 0.043 </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <value> 0.043 </value>
        </product>
      </function>
      <function name="aero/coefficient/CDalpha">
        <description> Drag_due_to_alpha, C_D_alpha = 0.03 /rad </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> aero/alpha-rad </property>
          <value> 0.03 </value>
        </product>
      </function>
      <function name="aero/coefficient/CDde">
        <description> Drag_due_to_elevator, C_D_delta_e = 0.0135 /rad, on |delta_e| </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <abs> <property> fcs/elevator-pos-rad </property> </abs>
          <value> 0.0135 </value>
        </product>
      </function>
    </axis>

    <axis name="SIDE">
      <function name="aero/coefficient/CYb">
        <description> Side_force_due_to_beta, C_Y_beta = -0.98 /rad </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> aero/beta-rad </property>
          <value> -0.98 </value>
        </product>
      </function>
      <function name="aero/coefficient/CYda">
        <description> Side_force_due_to_aileron, C_Y_delta_a = 0.075 /rad </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> fcs/left-aileron-pos-rad </property>
          <value> 0.075 </value>
        </product>
      </function>
      <function name="aero/coefficient/CYdr">
        <description> Side_force_due_to_rudder, C_Y_delta_r = 0.19 /rad </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> fcs/rudder-pos-rad </property>
          <value> 0.19 </value>
        </product>
      </function>
    </axis>

    <axis name="ROLL">
      <function name="aero/coefficient/Clb">
        <description> Roll_moment_due_to_beta, C_ell_beta = -0.13 /rad </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> aero/beta-rad </property>
          <value> -0.13 </value>
        </product>
      </function>
      <function name="aero/coefficient/Clp">
        <description> Roll_moment_due_to_roll_rate, C_ell_p = -0.51 </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> aero/bi2vel </property>
          <property> velocities/p-aero-rad_sec </property>
          <value> -0.51 </value>
        </product>
      </function>
      <function name="aero/coefficient/Clr">
        <description> Roll_moment_due_to_yaw_rate, C_ell_r = 0.25 </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> aero/bi2vel </property>
          <property> velocities/r-aero-rad_sec </property>
          <value> 0.25 </value>
        </product>
      </function>
      <function name="aero/coefficient/Clda">
        <description> Roll_moment_due_to_aileron, C_ell_delta_a = 0.17 /rad </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> fcs/left-aileron-pos-rad </property>
          <value> 0.17 </value>
        </product>
      </function>
      <function name="aero/coefficient/Cldr">
        <description> Roll_moment_due_to_rudder, C_ell_delta_r = 0.0024 /rad </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> fcs/rudder-pos-rad </property>
          <value> 0.0024 </value>
        </product>
      </function>
    </axis>

    <axis name="PITCH">
      <function name="aero/coefficient/Cm0">
        <description> Pitch_moment_at_zero_alpha, C_m_0 = 0.0135 </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/cbarw-ft </property>
          <value> 0.0135 </value>
        </product>
      </function>
      <function name="aero/coefficient/Cmalpha">
        <description> Pitch_moment_due_to_alpha, C_m_alpha = -2.74 /rad </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/cbarw-ft </property>
          <property> aero/alpha-rad </property>
          <value> -2.74 </value>
        </product>
      </function>
      <function name="aero/coefficient/Cmq">
        <description> Pitch_moment_due_to_pitch_rate, C_m_q = -38.21 </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/cbarw-ft </property>
          <property> aero/ci2vel </property>
          <property> velocities/q-aero-rad_sec </property>
          <value> -38.21 </value>
        </product>
      </function>
      <function name="aero/coefficient/Cmde">
        <description> Pitch_moment_due_to_elevator, C_m_delta_e = -0.99 /rad </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/cbarw-ft </property>
          <property> fcs/elevator-pos-rad </property>
          <value> -0.99 </value>
        </product>
      </function>
    </axis>

    <axis name="YAW">
      <function name="aero/coefficient/Cnb">
        <description> Yaw_moment_due_to_beta, C_n_beta = 0.073 /rad </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> aero/beta-rad </property>
          <value> 0.073 </value>
        </product>
      </function>
      <function name="aero/coefficient/Cnp">
        <description> Yaw_moment_due_to_roll_rate, C_n_p = 0.069 </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> aero/bi2vel </property>
          <property> velocities/p-aero-rad_sec </property>
          <value> 0.069 </value>
        </product>
      </function>
      <function name="aero/coefficient/Cnr">
        <description> Yaw_moment_due_to_yaw_rate, C_n_r = -0.095 </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> aero/bi2vel </property>
          <property> velocities/r-aero-rad_sec </property>
          <value> -0.095 </value>
        </product>
      </function>
      <function name="aero/coefficient/Cnda">
        <description> Yaw_moment_due_to_aileron, C_n_delta_a = -0.011 /rad </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> fcs/left-aileron-pos-rad </property>
          <value> -0.011 </value>
        </product>
      </function>
      <function name="aero/coefficient/Cndr">
        <description> Yaw_moment_due_to_rudder, C_n_delta_r = -0.069 /rad </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> fcs/rudder-pos-rad </property>
          <value> -0.069 </value>
        </product>
      </function>
    </axis>
  </aerodynamics>

</fdm_config>
