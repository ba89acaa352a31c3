# No deployment: the tether is at full length from the start (Fig. 6).
scheme: none
