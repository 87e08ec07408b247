"""``hil commission``: commissioning one drive over SDO and PDO only, as on a real one (being built)."""
