"""Mapping: the neural map's kinds (:mod:`.maps`, a registry), volume rendering
(:mod:`.render`, :mod:`.rays`), the optimiser (:mod:`.adam`, :mod:`.mapper`), the map
server and the process it may run in (:mod:`.map_server`, :mod:`.remote_map`,
:mod:`.map_process`), which keyframes a round trains on (:mod:`.rounds`), the map's box
(:mod:`.map_extent`) and background inpainting from the keyframes (:mod:`.inpaint`)."""
