"""The local web app: server and three.js viewer."""
