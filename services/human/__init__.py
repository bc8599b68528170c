"""Human-interaction force generators: contact environments, a guiding person, a leg in a cuff."""
