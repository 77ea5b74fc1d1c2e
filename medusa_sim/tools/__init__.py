"""Tools for looking at runs as users see them."""
