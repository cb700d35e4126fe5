"""Plans: the raster scan, the calibration's acquisitions, and the stubs they are built from."""
