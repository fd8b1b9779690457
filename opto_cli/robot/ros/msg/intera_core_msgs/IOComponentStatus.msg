string name
IOStatus status
