"""The physics: muscle (3.1, 3.4-3.5), valve (3.2-3.3), joint (3.19-3.22), chain (rigid
bodies), arm (3.24), and the ionic-polymer bender of chapter 2 (eap)."""
