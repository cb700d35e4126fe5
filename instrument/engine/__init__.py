"""One engine runs every plan: messages, plans, typed states and events (docs/development.md)."""
