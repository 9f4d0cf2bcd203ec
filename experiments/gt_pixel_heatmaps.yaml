# Appendix figure: GT-pixel distribution over the RGB region (raw, clipped at p99.5 and p98).
artefact: "Appendix figure: GT-pixel distribution (raw, p99.5, p98)"
report: gt_pixel_heatmaps
