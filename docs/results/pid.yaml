/controller:
  ros__parameters:
    method: pid
