"""Pure numerics (numpy + pinocchio). Never imports rclpy or any message package."""
