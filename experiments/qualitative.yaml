# Appendix figures: qualitative R2R / RxR episodes of the full model (frames with the
# predicted pixel, top-down path).
artefact: "Appendix figures: qualitative R2R / RxR episodes"
report: qualitative
rows:
  goal2pixel: {label: Goal2Pixel (ours)}
eval: [policy=vlm, qualitative=3]
