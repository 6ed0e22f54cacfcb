/controller:
  ros__parameters:
    method: dsc
