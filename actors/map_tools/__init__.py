"""`scenaug maps`: listing, drawing, generating and importing maps, and building suites."""
