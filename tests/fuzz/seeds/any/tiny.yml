%YAML:1.0
---
vocabulary:
   k: 2
   L: 2
   scoringType: 0
   weightingType: 0
   nodes:
      - { nodeId:1, parentId:0, weight:0.5,
          descriptor:"0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 " }
      - { nodeId:2, parentId:0, weight:0.,
          descriptor:"255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 " }
      - { nodeId:3, parentId:2, weight:1.25,
          descriptor:"15 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 " }
      - { nodeId:4, parentId:2, weight:1.0000000000000001e-05,
          descriptor:"255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 254 " }
   words:
      - { wordId:0, nodeId:1 }
      - { wordId:1, nodeId:3 }
      - { wordId:2, nodeId:4 }
