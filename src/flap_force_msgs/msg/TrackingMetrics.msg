# Force-tracking quality over a sliding window (metrics -> recorder, users).

std_msgs/Header header      # stamp: end of the window

float64 window              # window length [s]
uint32 samples              # number of samples in the window [-]
float64 mean_abs_error      # mean |reference - force| [N]
float64 rms_error           # root-mean-square error [N]
float64 max_abs_error       # maximum |reference - force| [N]
float64 chattering_tv       # total variation of the valve command per second [V/s]
float64 chattering_hf_rms   # RMS of the valve command's content above the cutoff (default 10 Hz) [V]
float64 saturation_fraction # share of samples where the valve command was limited [-], in [0, 1]
