string name
string format
string data
IOStatus status
