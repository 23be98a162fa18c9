"""LiDAR perception: a simulated LDS-02, the sensor-health judge and the obstacle tracker."""
