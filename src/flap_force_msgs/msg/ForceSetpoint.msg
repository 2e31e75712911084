# Desired normal polishing force at the contact point (setpoint_generator -> controller, metrics).

std_msgs/Header header      # stamp: time the setpoint applies to; frame_id: tool contact frame

float64 force               # desired normal force [N], >= 0
float64 force_rate          # first time derivative of the desired force [N/s]
float64 force_accel         # second time derivative of the desired force [N/s^2]
float64 arc_length          # arc length along the CNC path at the contact point [mm]; 0 outside path mode
float64 curvature_radius    # signed workpiece curvature radius at the contact point [mm]:
                            # > 0 convex, < 0 concave, +inf flat (or no path)
