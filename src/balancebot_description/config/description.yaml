# balancebot_description node parameters, keyed by node name.
description_publisher:
  ros__parameters:
    urdf_path: ''   # '': the installed share/balancebot_description/urdf/balancebot.urdf
