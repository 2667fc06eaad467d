"""The plugin's own tests run inner pytest sessions."""

