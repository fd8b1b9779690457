time time
IOComponentStatus device
IODataStatus[] ports
IODataStatus[] signals
time[] commands
string[] responses
