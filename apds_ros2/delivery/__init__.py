"""The delivery service (DS): links SS and AGV, reports pickups and deliveries to the ECS."""
