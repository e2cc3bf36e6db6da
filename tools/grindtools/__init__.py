"""grindtools: the offline tools of libgrind (simulator front end, outputs, pictures)."""
