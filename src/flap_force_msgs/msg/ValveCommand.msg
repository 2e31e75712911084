# Command to the proportional valve that feeds the force cylinder (controller -> plant_sim or daq_bridge).
# The same type carries valve_applied (plant_sim or daq_bridge -> recorder): the voltage the valve side
# applied, stamped when it began to act; it holds until the next valve_applied message.
# The valve is a 5/3 proportional valve of the Festo MPYE class: 0 V exhausts the chamber fully,
# the neutral voltage closes both ports, 10 V opens supply to chamber fully.

std_msgs/Header header      # stamp: time the command was computed (valve_applied: when applied); frame_id: unused

float64 voltage             # commanded valve voltage [V], within [0, 10]
bool limited                # true when the controller output was clipped to the voltage limits
bool safe_state             # true when this command is the valve's safe state (chamber exhausted, no force)
string fault                # name of the fault that caused the safe state (e.g. "stale_force"); empty when none
