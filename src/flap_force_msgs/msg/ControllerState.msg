# Internal state of the force controller at one control period (controller -> metrics, recorder).
# Error convention: e = measured - reference (the paper's e = x - x_d).

std_msgs/Header header      # stamp: time of the control update

string controller           # active law: "afsmc", "pid", "smc_sgn" or "smc_sat"
float64 reference           # reference force x_d [N]
float64 measured            # measured force x [N] (tare and gravity compensation applied)
float64 error               # tracking error e = x - x_d [N]
float64 error_rate          # filtered error rate de/dt [N/s]
float64 sliding_variable    # s = c1 e + de/dt [N/s]; NaN for PID
float64 command_raw         # valve command before limiting [V]
float64 command             # valve command after limiting [V]
float64 f_hat               # estimate of the drift term f of x'' = f + g u [N/s^2]; NaN where unused
float64 g_hat               # estimate of the input gain g [N/(s^2 V)]; NaN where unused
bool safe_state             # true while the controller holds the valve in its safe state
