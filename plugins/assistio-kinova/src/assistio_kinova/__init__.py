"""The Kinova Jaco Gen2 (j2s7s300) as an assistio arm, through Kinova's SDK library."""
