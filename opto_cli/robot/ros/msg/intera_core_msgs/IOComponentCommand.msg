time time
string op
string args
