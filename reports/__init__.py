"""Human-readable reports (text and PNG) of what the numerics found."""
