# Appendix figure: ViKeyMem keyframes of training episodes with their BEV map.
artefact: "Appendix figure: ViKeyMem keyframes with BEV map"
report: vikeymem_visualisation
