<?xml version="1.0"?>
<!-- aftc-sitl dialect: motor-fault injection, fault status and plant truth.
     Includes development.xml (itself common.xml) for AVAILABLE_MODES / CURRENT_MODE.
     Ids 52600-52609 are unused by every dialect pymavlink ships. -->
<mavlink>
  <include>development.xml</include>
  <version>3</version>
  <dialect>52</dialect>
  <enums>
    <enum name="AFTC_FAULT_TYPE">
      <description>How a motor fault manifests itself in the plant.</description>
      <entry value="0" name="AFTC_FAULT_TYPE_LOE"><description>Partial loss of effectiveness: thrust and torque scaled by (1 - loss).</description></entry>
      <entry value="1" name="AFTC_FAULT_TYPE_OFF"><description>Motor off: no thrust (loss ignored).</description></entry>
      <entry value="2" name="AFTC_FAULT_TYPE_STUCK"><description>Rotor stuck at its speed at onset.</description></entry>
    </enum>
    <enum name="AFTC_RECONFIG_MODE">
      <description>Control reconfiguration applied after a detected fault.</description>
      <entry value="0" name="AFTC_RECONFIG_NONE"><description>None (passive fault tolerance only).</description></entry>
      <entry value="1" name="AFTC_RECONFIG_ADDITION"><description>Addition: (1 + F) times the nominal squared speed.</description></entry>
      <entry value="2" name="AFTC_RECONFIG_SCALING"><description>Scaling: nominal squared speed over (1 - F).</description></entry>
    </enum>
    <enum name="MAV_CMD">
      <entry value="52600" name="MAV_CMD_AFTC_INJECT_MOTOR_FAULT" hasLocation="false" isDestination="false">
        <description>Inject a physical motor fault in the simulated plant. Handled by the plant; the autopilot only routes it and never reads it.</description>
        <param index="1" label="Motor" minValue="1" maxValue="4" increment="1">Motor number (1-4).</param>
        <param index="2" label="Loss" minValue="0" maxValue="1">Loss of effectiveness (0-1), for AFTC_FAULT_TYPE_LOE.</param>
        <param index="3" label="Type" enum="AFTC_FAULT_TYPE">Fault type.</param>
        <param index="4" label="Delay" units="s" minValue="0">Delay from reception to onset, in simulated seconds (0 = now).</param>
        <param index="5" label="Onset" units="s">Absolute onset in simulated seconds (0, NaN or negative: use Delay).</param>
        <param index="6">Empty.</param>
        <param index="7">Empty.</param>
      </entry>
      <entry value="52601" name="MAV_CMD_AFTC_CLEAR_MOTOR_FAULTS" hasLocation="false" isDestination="false">
        <description>Clear injected motor faults in the simulated plant.</description>
        <param index="1" label="Motor" minValue="0" maxValue="4" increment="1">Motor number (1-4), 0 for all.</param>
        <param index="2">Empty.</param>
        <param index="3">Empty.</param>
        <param index="4">Empty.</param>
        <param index="5">Empty.</param>
        <param index="6">Empty.</param>
        <param index="7">Empty.</param>
      </entry>
      <entry value="52602" name="MAV_CMD_AFTC_PAYLOAD" hasLocation="false" isDestination="false">
        <description>Pick up (mass > 0) or drop (mass 0) a payload in the simulated plant: a point mass at an offset from the body's reference point. Handled by the plant; the autopilot only routes it and is not told.</description>
        <param index="1" label="Mass" units="kg" minValue="0">Payload mass; 0 drops the payload carried.</param>
        <param index="2" label="X" units="m">Offset forward (body FLU) from the reference point.</param>
        <param index="3" label="Y" units="m">Offset left (body FLU).</param>
        <param index="4" label="Z" units="m">Offset up (body FLU).</param>
        <param index="5" label="Delay" units="s" minValue="0">Delay from reception to the change, in simulated seconds (0 = now).</param>
        <param index="6" label="Onset" units="s">Absolute time of the change in simulated seconds (0, NaN or negative: use Delay).</param>
        <param index="7">Empty.</param>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="52600" name="AFTC_FAULT_STATUS">
      <description>The autopilot's view of motor faults: its observer's estimates, detection, isolation and reconfiguration. Never the plant's truth.</description>
      <field type="uint64_t" name="time_usec" units="us">Vehicle time (simulated in lockstep).</field>
      <field type="float[4]" name="loss_estimate">Filtered loss-of-effectiveness estimate per motor (0 = healthy).</field>
      <field type="float[4]" name="loss_applied">Loss used by the reconfiguration per motor (isolated motors only).</field>
      <field type="float[6]" name="residual">Sliding-mode observer injection (x, y, z, phi, theta, psi accelerations), vehicle's z-up frame.</field>
      <field type="float" name="detection_time" units="s">Time of detection (NaN if none).</field>
      <field type="uint8_t" name="detected">1 once a fault is detected.</field>
      <field type="uint8_t" name="isolated_mask">Bit i set: motor i+1 isolated as faulty.</field>
      <field type="uint8_t" name="reconfig_mode" enum="AFTC_RECONFIG_MODE">Reconfiguration mode in use.</field>
    </message>
    <message id="52601" name="AFTC_PLANT_TRUTH">
      <description>The simulated plant's true faults and rotor speeds, for logs only. Sent by the plant; the autopilot routes it and never reads it.</description>
      <field type="uint64_t" name="time_usec" units="us">Simulated time.</field>
      <field type="float[4]" name="effectiveness">True effectiveness per motor (1 = healthy).</field>
      <field type="float[4]" name="rotor_speed" units="rad/s">True rotor speeds.</field>
      <field type="uint8_t[4]" name="fault_type" enum="AFTC_FAULT_TYPE">Fault type per motor (meaningful where effectiveness is below 1 or stuck_mask is set).</field>
      <field type="uint8_t" name="stuck_mask">Bit i set: rotor i+1 stuck.</field>
      <field type="uint8_t" name="status">Plant status: 0 landed, 1 airborne, 2 crashed.</field>
    </message>
    <message id="52602" name="AFTC_CONTROL">
      <description>The sliding-mode controller's outputs, for logs and plots.</description>
      <field type="uint64_t" name="time_usec" units="us">Vehicle time.</field>
      <field type="float[4]" name="u">Control inputs U1 (N), U2, U3, U4 (N m), paper's frame.</field>
      <field type="float[4]" name="sliding">Sliding variables s for z, phi, theta, psi.</field>
      <field type="float[4]" name="rotor_cmd" units="rad/s">Commanded rotor speeds.</field>
      <field type="float[3]" name="attitude_desired" units="rad">Desired phi, theta, psi, paper's frame.</field>
    </message>
  </messages>
</mavlink>
