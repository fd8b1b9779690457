string tag
string DOWN = down
string READY = ready
string BUSY = busy
string UNREADY = unready
string ERROR = error
string id
string detail
