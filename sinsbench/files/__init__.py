"""Files people write and the project ships: checked TOML reading, device profiles (with their EDS),
site and coefficient-set files, and where the shipped profiles live."""
