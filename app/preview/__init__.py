"""The relighting preview's GPU renderer (OpenGL through moderngl, no Qt), headless or in a widget."""
