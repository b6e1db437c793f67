"""Pictures of trees: text, DOT, SVG (no Graphviz needed), PNG, Mermaid, live terminal."""
