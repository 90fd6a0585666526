# Held-out phrasing for `crog evaluate --phrasing heldout` (crog_ros.data.phrasing_heldout).
# Dataset generation for training NEVER reads this file (tests/test_phrasing.py checks that, and
# that nothing here is a training carrier, decoration or name). The benchmark keeps each
# expression's target and program, rebuilds its noun phrase and puts it into one of these
# carriers; where a category has a held-out everyday name that covers exactly the objects the
# original noun covered in that scene, the noun becomes that name.
#
# carriers: sentence frames by mood; {np} is the noun phrase ("red apple left of the bowl").
# addresses / polite_start / polite_end / end_marks: decorations, as in crog_ros.data.phrasing.
# everyday_names: category -> held-out names; a name listed under several categories covers
# all of them ("piece of fruit").
# fillers: words that add no meaning (hesitations, a name for the robot); `--phrasing filler`
# inserts one or two of them at random word boundaries of the split's own sentences.

carriers:
  command:
    - "go ahead and grab the {np}"
    - "get rid of the {np}"
    - "drop the {np} into the bin"
    - "tidy away the {np}"
    - "start with the {np}"
    - "deal with the {np} first"
    - "scoop up the {np}"
    - "bin the {np}"
  request:
    - "would you be so kind as to fetch the {np}"
    - "mind passing me the {np}"
    - "any chance you could bring over the {np}"
    - "be a dear and hand over the {np}"
    - "i'd appreciate it if you took the {np}"
  wish:
    - "i could use the {np}"
    - "i'm after the {np}"
    - "i'm looking for the {np}"
    - "what i want is the {np}"
    - "the {np} has to go"
  question:
    - "mind grabbing the {np}"
    - "could you possibly fetch the {np}"
    - "is it possible to pass me the {np}"
    - "where's the {np}, can you hand it over"
  bare:
    - "just the {np}"
    - "{np}, that one"
mood_weights: {command: 0.4, request: 0.2, wish: 0.1, question: 0.1, bare: 0.2}
addresses: ["excuse me,", "yo robot,", "listen,", "ok buddy,"]
polite_start: ["kindly", "if you would,"]
polite_end: [", cheers", ", much appreciated", "if you don't mind", ", ta"]
fillers: [um, uh, erm, hmm, basically, actually, honestly, literally, robbie, jarvis]
end_marks: {command: [".", "!"], request: ["?", "."], wish: ["."], question: ["?"], bare: ["."]}

everyday_names:
  apple: [piece of fruit]
  banana: [piece of fruit]
  lemon: [piece of fruit, citrus]
  lime: [piece of fruit, citrus]
  orange: [piece of fruit, citrus]
  peach: [piece of fruit]
  pear: [piece of fruit]
  tomato: [piece of fruit, veggie]
  bell_pepper: [veggie]
  potato: [veggie]
  ball: [plaything]
  bowl: [basin]
  cereal_box: [breakfast cereal, carton]
  food_box: [carton]
  kleenex: [tissue pack, carton]
  toothpaste: [tooth paste, carton]
  coffee_mug: [teacup]
  instant_noodles: [ramen, pot noodle]
  food_can: [tinned food]
  soda_can: [fizzy drink, pop can]
  shampoo: [hair wash]
  marker: [felt-tip]
  flashlight: [lamp]
  food_bag: [packet, pouch]
  hand_towel: [rag]
  sponge: [scrubber]
  stapler: [staple gun]
  glue_stick: [adhesive]
