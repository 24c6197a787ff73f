"""balancebot robot description: URDF, its publisher, URDF kinematics, viewer configs."""
