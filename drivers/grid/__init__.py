"""The suction-grid driver: FlexDraper's drape tool (rows × cols cups on linear actuators)."""
