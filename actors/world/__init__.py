"""The navigation world: pymunk scene, LiDAR, robot motion, the episode kernel, the gymnasium env, K batched worlds and rendering."""
