"""The Universal Robots UR5e as an assistio arm: RTDE codec, client, dashboard, script."""
