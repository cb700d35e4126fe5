"""Device interfaces, the plugin registry, the scan plan and runner, and the dataset store. No Qt here."""
