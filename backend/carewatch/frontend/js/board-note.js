// What the boards a patient wears measure, in plain words (and why a board draws no walk shapes).
import { h } from "./ui.js";

export function boardMeasures(boards) {
  if (!boards.length) return null;
  return h("div", { class: "board-measures", id: "board-measures" },
    boards.map(b => h("p", { class: b.heading_source === "none" ? "note" : "muted" }, h("strong", {}, `Board ${b.serial_number}: `), b.measures)));
}
