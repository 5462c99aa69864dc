"""agent_bridge: one vehicle's companion computer running the coverage law."""
