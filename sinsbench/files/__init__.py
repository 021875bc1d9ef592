"""Files people write and the project ships: checked TOML reading, device profiles (with their EDS) and
where the shipped profiles live."""
